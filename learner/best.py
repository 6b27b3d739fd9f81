"""The best policy by a periodic evaluation: `tadpo eval` of a policy checkpoint in a low-priority subprocess, its
score compared with the best so far, the winner kept as ``best.pt``.

    RUN_DIR/best.pt            the policy checkpoint that scored best so far (policy format: `tadpo eval`,
                               `tadpo export` and `--init-from` read it)
    RUN_DIR/best.json          {"version", "score": {"sr", "cp"}, "categories": {CAT: {"sr", "cp"}}, "split",
                               "env_steps", "time"}: read back on --resume
    RUN_DIR/eval/              the candidate under evaluation, its result JSON and eval.log (every evaluation's output)

The score is the mean over the evaluated categories of each category's sr (each category weighs the same whatever
its task count), ties broken by the same mean of cp; a candidate replaces the best only when strictly better. The
learner's training thread only writes the candidate and polls the child: the evaluation runs at the lowest priority
(``os.nice(19)``, one torch thread), one at a time, and a failed one is logged and counted, never raised.

    keeper = BestKeeper(run_dir, every_s=600, command=partial(eval_argv, split="train", ...), best=read_best(run_dir))
    while training:
        ...
        if (done := keeper.poll(env_steps)) is not None:
            record.evaluation(done)  # eval/sr_<category>, ...
        keeper.maybe_start(time.monotonic(), version, write_candidate)
    keeper.close()  # an evaluation still running is killed
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger("tadpo.learner")

BEST, BEST_JSON, EVAL_DIR = "best.pt", "best.json", "eval"
CANDIDATE, RESULT, EVAL_LOG = "candidate.pt", "candidate.json", "eval.log"
CATEGORIES = ("obstacles", "slopes", "hybrid")  # sim.config.CATEGORIES, named here so the learner never imports sim
REPO = Path(__file__).resolve().parents[1]
# the child lowers its own priority before it imports anything: no preexec_fn, which is unsafe in a threaded parent
CHILD = "import os, sys; os.nice(19); from deploy.cli import main; sys.exit(main(sys.argv[1:]))"


@dataclass(frozen=True)
class Score:
    """What "better" compares: mean sr over categories, then mean cp."""

    sr: float
    cp: float


def eval_score(result: dict[str, Any]) -> Score:
    """The score of a `tadpo eval --json` result; a ValueError when it has no categories or a non-finite metric."""
    cats = result.get("categories") or {}
    if not cats:
        raise ValueError("the evaluation reports no categories")
    sr = sum(float(m["sr"]) for m in cats.values()) / len(cats)
    cp = sum(float(m["cp"]) for m in cats.values()) / len(cats)
    if not (math.isfinite(sr) and math.isfinite(cp)):
        raise ValueError(f"non-finite score sr={sr} cp={cp}")
    return Score(sr, cp)


def is_better(score: Score, best: Score | None) -> bool:
    """Strictly better than the best so far (none yet: any score is): sr first, cp breaks a tie in sr."""
    return best is None or (score.sr, score.cp) > (best.sr, best.cp)


def eval_scalars(result: dict[str, Any], score: Score, version: int, improved: bool) -> dict[str, float]:
    """The scalars one evaluation logs: ``eval/sr_<category>``, ``eval/cp_<category>``, the score, the version."""
    out = {"eval/sr": score.sr, "eval/cp": score.cp, "eval/version": float(version), "eval/improved": float(improved)}
    for cat, m in result["categories"].items():
        out[f"eval/sr_{cat}"], out[f"eval/cp_{cat}"] = float(m["sr"]), float(m["cp"])
    return out


def eval_categories(env_id: str, given: str) -> tuple[str, ...]:
    """``given`` (comma-separated), else the category of an off-road env id (tadpo/OffRoad-obstacles-student-v0),
    else all three (the mixed env, or an id that names none)."""
    if given.strip():
        cats = tuple(c.strip() for c in given.split(",") if c.strip())
        unknown = sorted(set(cats) - set(CATEGORIES))
        if unknown:
            raise ValueError(f"best_eval_categories: unknown {unknown}; known: {list(CATEGORIES)}")
        return cats
    found = re.search(r"OffRoad-([a-z]+)-", env_id)
    return (found.group(1),) if found and found.group(1) in CATEGORIES else CATEGORIES


def eval_argv(candidate: Path, out: Path, *, split: str, categories: tuple[str, ...], tasks_dir: str = "",
              max_tasks: int = 0, episodes: int = 1, world_config: str = "") -> list[str]:
    """`tadpo eval` of the candidate checkpoint, run by a child that lowered its own priority first."""
    argv = [sys.executable, "-c", CHILD, "eval", "--controller", "policy", "--checkpoint", str(candidate),
            "--split", split, "--categories", *categories, "--episodes-per-task", str(episodes), "--json", str(out),
            "--quiet"]
    if tasks_dir:
        argv += ["--tasks-dir", tasks_dir]
    if max_tasks > 0:
        argv += ["--max-tasks", str(max_tasks)]
    if world_config:
        argv += ["--config", world_config]
    return argv


def read_best(run_dir: str | Path) -> dict[str, Any] | None:
    """best.json of a run directory (None when there is none, or it is unreadable: logged)."""
    path = Path(run_dir) / BEST_JSON
    if not path.is_file():
        return None
    try:
        best = json.loads(path.read_text())
        Score(float(best["score"]["sr"]), float(best["score"]["cp"]))
    except (OSError, ValueError, KeyError, TypeError) as err:
        log.error("%s is unreadable (%s): the best so far starts afresh", path, err)
        return None
    return best


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)


class BestKeeper:
    """The process side: one evaluation in flight at most, started when due, read when it has finished."""

    def __init__(self, run_dir: str | Path, every_s: float, command: Callable[[Path, Path], list[str]],
                 best: dict[str, Any] | None = None, timeout_s: float = 1800.0):
        self.dir = Path(run_dir)
        self.every_s, self.timeout_s, self._command = every_s, timeout_s, command
        self.best = best  # best.json's content: what a candidate must beat
        self.evals = self.errors = 0
        self._proc: subprocess.Popen | None = None
        self._started = self._next = time.monotonic() + every_s
        self._version = -1  # the version in flight (or last evaluated): the same weights are not evaluated twice
        self._log: Any = None

    @property
    def best_score(self) -> Score | None:
        return None if self.best is None else Score(float(self.best["score"]["sr"]), float(self.best["score"]["cp"]))

    @property
    def running(self) -> bool:
        return self._proc is not None

    def maybe_start(self, now: float, version: int, write_candidate: Callable[[Path], None]) -> bool:
        """Start an evaluation of ``version`` when one is due, none is running and the weights are new;
        ``write_candidate(path)`` writes the policy checkpoint (the learner's part)."""
        if self._proc is not None or now < self._next or version == self._version:
            return False
        self._next, self._version = now + self.every_s, version
        work = self.dir / EVAL_DIR
        try:
            work.mkdir(parents=True, exist_ok=True)
            (work / RESULT).unlink(missing_ok=True)
            write_candidate(work / CANDIDATE)
            self._log = open(work / EVAL_LOG, "a")  # noqa: SIM115 (closed by _finish)
            self._log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} version {version}\n")
            self._log.flush()
            # one torch thread and no progress bar: a background job on a small machine
            env = {**os.environ, "OMP_NUM_THREADS": "1", "TQDM_DISABLE": "1",
                   "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p)}
            self._proc = subprocess.Popen(self._command(work / CANDIDATE, work / RESULT), stdout=self._log,
                                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                          start_new_session=True)  # its own group: close() kills it whole
        except (OSError, RuntimeError) as err:  # torch.save reports a full disk as a RuntimeError
            self._failed(f"could not start the evaluation of version {version} ({type(err).__name__}: {err})")
            return False
        self._started = now
        log.info("best: evaluating version %d in the background (pid %d)", version, self._proc.pid)
        return True

    def poll(self, env_steps: int) -> dict[str, float] | None:
        """The scalars of an evaluation that has finished since the last poll (None while none has); a winner is
        kept as best.pt / best.json on the way. A running one past its timeout is killed and counted as failed."""
        if self._proc is None:
            return None
        code = self._proc.poll()
        if code is None:
            if time.monotonic() - self._started > self.timeout_s:
                self._kill()
                self._failed(f"the evaluation of version {self._version} ran past {self.timeout_s:.0f} s: killed")
            return None
        self._close_proc()
        if code != 0:
            self._failed(f"the evaluation of version {self._version} exited with {code}; see {self._log_path()}")
            return None
        try:
            return self._judge(env_steps)
        except (OSError, ValueError, KeyError, TypeError) as err:
            self._failed(f"the evaluation of version {self._version} gave no usable result ({err})")
            return None

    def _judge(self, env_steps: int) -> dict[str, float]:
        work = self.dir / EVAL_DIR
        result = json.loads((work / RESULT).read_text())
        score = eval_score(result)
        improved = is_better(score, self.best_score)
        self.evals += 1
        if improved:
            os.replace(work / CANDIDATE, self.dir / BEST)  # same directory tree: an atomic rename
            self.best = {"version": self._version, "score": {"sr": score.sr, "cp": score.cp},
                         "categories": {c: {"sr": float(m["sr"]), "cp": float(m["cp"])}
                                        for c, m in result["categories"].items()},
                         "split": result.get("split"), "env_steps": int(env_steps), "time": time.time()}
            _write_json(self.dir / BEST_JSON, self.best)
            log.info("best: version %d scores sr %.3f cp %.3f, the best so far -> %s", self._version, score.sr,
                     score.cp, self.dir / BEST)
        else:
            best = self.best_score
            log.info("best: version %d scores sr %.3f cp %.3f, not above version %s (sr %.3f cp %.3f)", self._version,
                     score.sr, score.cp, self.best["version"], best.sr, best.cp)
        return eval_scalars(result, score, self._version, improved)

    def _failed(self, why: str) -> None:
        self.errors += 1
        log.error("best: %s; training goes on", why)

    def _log_path(self) -> Path:
        return self.dir / EVAL_DIR / EVAL_LOG

    def _kill(self) -> None:
        if self._proc is None:
            return
        try:
            os.killpg(self._proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._proc.wait(timeout=10)
        self._close_proc()

    def _close_proc(self) -> None:
        self._proc = None
        if self._log is not None:
            self._log.close()
            self._log = None

    def close(self) -> None:
        """Kill an evaluation still running (the learner is stopping: its result would have no reader)."""
        if self._proc is not None:
            log.info("best: stopping, the evaluation of version %d is abandoned", self._version)
            self._kill()
