"""Replay a shipped champion on fresh lifetimes and draw the paper's Fig. 6 layout.

    python examples/replay_champion.py [--champion redesign-pm-t12] [--task os]
                                       [--lifetimes 10] [--trials 6] [--out fig6.png]

Prints how often each trial was answered correctly, then draws every lifetime's path per
trial (the figure needs the ``plot`` extra).
"""

from __future__ import annotations

import argparse

from hcce.experiments import replay as rp
from hcce.viz.trials import trial_figure


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--champion", default="redesign-pm-t12", help="shipped name or run dir")
    ap.add_argument("--task", default="os", help="ss, os or any")
    ap.add_argument("--lifetimes", type=int, default=10)
    ap.add_argument("--trials", type=int, default=6, help="trials per lifetime (T)")
    ap.add_argument("--out", default="fig6.png")
    args = ap.parse_args(argv)

    champion = rp.with_trials(rp.load(args.champion), args.trials)
    result = rp.replay(champion, args.task, lifetimes=args.lifetimes, seed=0)
    per_trial = result.trial_correct.mean(axis=0)  # [T]: fraction of lifetimes correct
    for t, p in enumerate(per_trial, start=1):
        print(f"trial {t}: correct in {p:.0%} of {args.lifetimes} lifetimes")
    trial_figure(result, champion.experiment.world).savefig(args.out, dpi=110)
    print(f"figure: {args.out}")
    return {"per_trial": per_trial, "figure": args.out}


if __name__ == "__main__":
    main()
