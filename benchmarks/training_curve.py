"""A training curve from the episode log of `tadpo monitor --episodes FILE`: sr and cp per task category against the
samples the learner had trained on when the episode's policy was published (version x batch_steps).

    python -m benchmarks.training_curve runs/ppo-teacher/episodes.jsonl --batch-steps 4096 \\
        --png docs/img/ppo_teacher_curve.png --json docs/figures/ppo_teacher_curve.json

Episodes are binned by policy version (``--bin`` versions per bin); a bin's sr / cp are the means over the episodes
that ENDED under those versions, as the actors drove them (sampled actions, not the mode), so they lag and undercount
what a mode-action evaluation (`tadpo eval`) of the same weights shows; ``--mode-evals DIR`` marks such evaluations
(files v<VERSION>.json) on the figure. Needs matplotlib for ``--png`` (the bench extra).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path
from typing import Any


def read_episodes(path: str | Path) -> list[dict[str, Any]]:
    """Episode reports of a JSONL log; a line that is not a JSON object with version and metrics is an error."""
    out = []
    for i, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
            int(e["version"]), dict(e["metrics"])
        except (ValueError, KeyError, TypeError) as err:
            raise ValueError(f"{path}:{i}: not an episode report ({err})") from None
        out.append(e)
    return out


def curve(episodes: list[dict[str, Any]], batch_steps: int, bin_versions: int) -> list[dict[str, Any]]:
    """One row per bin of versions: trained samples at the bin's start, episodes, and sr / cp / return per category
    (and over all)."""
    bins: dict[int, list[dict]] = collections.defaultdict(list)
    for e in episodes:
        bins[int(e["version"]) // bin_versions].append(e)
    rows = []
    for b in sorted(bins):
        eps = bins[b]
        row: dict[str, Any] = {"version": b * bin_versions, "trained_samples": b * bin_versions * batch_steps,
                               "episodes": len(eps)}
        groups = collections.defaultdict(list)
        for e in eps:
            groups[e.get("category") or "all"].append(e)
            if e.get("category"):
                groups["all"].append(e)
        for cat, g in sorted(groups.items()):
            row[cat] = {"episodes": len(g), "sr": sum(e["metrics"].get("sr", 0.0) for e in g) / len(g),
                        "cp": sum(e["metrics"].get("cp", 0.0) for e in g) / len(g),
                        "return": sum(float(e["ret"]) for e in g) / len(g)}
        rows.append(row)
    return rows


def read_mode_evals(directory: str | Path, batch_steps: int) -> list[dict[str, Any]]:
    """`tadpo eval --json` results named v<VERSION>.json: (trained samples, per-category sr / cp) of each."""
    out = []
    for f in Path(directory).glob("v*.json"):
        if not f.stem[1:].isdigit():
            continue
        cats = json.loads(f.read_text())["categories"]
        out.append({"version": int(f.stem[1:]), "trained_samples": int(f.stem[1:]) * batch_steps,
                    **{c: {"sr": v["sr"], "cp": v["cp"], "episodes": v["episodes"]} for c, v in cats.items()}})
    return sorted(out, key=lambda r: r["version"])


def plot(rows: list[dict[str, Any]], path: Path, title: str, mode: list[dict[str, Any]] | None = None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cats = sorted({k for r in rows for k in r if isinstance(r[k], dict)})
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for i, cat in enumerate(cats):
        pts = [(r["trained_samples"] / 1e6, r[cat]) for r in rows if cat in r]
        x = [p[0] for p in pts]
        style = {"color": "k", "lw": 2} if cat == "all" else {"color": f"C{i}"}
        for ax, key in zip(axes, ("sr", "cp")):
            ax.plot(x, [p[1][key] for p in pts], label=cat, **style)
            marks = [(m["trained_samples"] / 1e6, m[cat][key]) for m in mode or [] if cat in m]
            if marks:
                ax.plot([p[0] for p in marks], [p[1] for p in marks], "o", ms=6, mfc="none", color=style["color"],
                        label=f"{cat}, mode action (eval)" if key == "cp" else None)
    for ax, key in zip(axes, ("success rate (sr)", "completion (cp)")):
        ax.set_xlabel("samples trained (millions)")
        ax.set_ylabel(key)
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0].axhline(0.9, color="k", ls="--", lw=1)
    axes[1].legend(loc="lower right", fontsize=7, ncol=2)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("episodes", help="JSONL written by `tadpo monitor --episodes FILE`")
    ap.add_argument("--batch-steps", type=int, required=True, help="the run's --batch-steps (samples per version)")
    ap.add_argument("--bin", type=int, default=20, help="policy versions per bin (default 20)")
    ap.add_argument("--title", default="training episodes (sampled actions)")
    ap.add_argument("--mode-evals", metavar="DIR", help="also mark `tadpo eval --json` results DIR/v<VERSION>.json "
                    "(mode action) on the figure")
    ap.add_argument("--png", metavar="FILE", help="write the figure")
    ap.add_argument("--json", metavar="FILE", help="write the rows")
    args = ap.parse_args(argv)
    try:
        rows = curve(read_episodes(args.episodes), args.batch_steps, args.bin)
    except (OSError, ValueError) as err:
        print(f"training_curve: {err}", file=sys.stderr)
        return 2
    for r in rows:
        cells = "  ".join(f"{c} sr {r[c]['sr']:.2f} cp {r[c]['cp']:.2f}" for c in sorted(r) if isinstance(r[c], dict))
        print(f"v{r['version']:>5}  {r['trained_samples'] / 1e6:6.2f} M  {r['episodes']:>4} eps  {cells}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1))
    mode = read_mode_evals(args.mode_evals, args.batch_steps) if args.mode_evals else None
    for m in mode or []:
        cells = "  ".join(f"{c} sr {m[c]['sr']:.2f} cp {m[c]['cp']:.2f}" for c in sorted(m) if isinstance(m[c], dict))
        print(f"v{m['version']:>5}  {m['trained_samples'] / 1e6:6.2f} M  mode eval  {cells}")
    if args.png:
        plot(rows, Path(args.png), args.title, mode)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
