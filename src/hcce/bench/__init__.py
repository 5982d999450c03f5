"""Benchmarks as code (docs/model.md §2): each module has ``run(quick, console)`` and prints ratios
measured side by side in one run. ``hcce bench NAME`` runs them at full size; the tests run
them at a tiny size."""
