#!/bin/sh
# Make sure a headless browser is there for the report test (tests/viz): Debian's chromium.
# Idempotent: nothing to do when /usr/bin/chromium exists; installs it as root; otherwise
# exits 0 quietly (the browser test then skips, saying why).
set -eu
if [ -x /usr/bin/chromium ]; then
    exit 0
fi
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium; } \
        >/dev/null 2>&1 || echo "ensure-chromium: could not install chromium" >&2
fi
exit 0
