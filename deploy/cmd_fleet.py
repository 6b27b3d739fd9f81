"""Fleet commands: learner, actor, run, scale, monitor, router, demo."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from actors.config import ActorConfig, demo_roots
from deploy.common import apply_config_file, env_policy_spec, parse_kv, setup_logging
from deploy.config_cli import add_config_args, config_values
from deploy.fleet_config import LABELLER_METAVAR, TEACHER_METAVAR, FleetConfig
from deploy.health import add_heartbeat_arg
from deploy.session_args import add_run_arg, add_session_args, default_endpoint, endpoint_help, session_config_from_args
from learner.config import ALGORITHM_NAMES, LearnerConfig
from protocol.session import listener_config, member_config

DEFAULT_ENV = "Pendulum-v1"
log = logging.getLogger("tadpo.cli")


# --- shared option groups --------------------------------------------------------------------------------------


def add_learner_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("learner")
    add_config_args(g, LearnerConfig)  # --algo, --batch-steps, ...: flags, defaults and help from the dataclass
    g.add_argument("--p", type=float, help="TADPO: probability of a TADPO minibatch (default 0.5, the thesis's best)")
    g.add_argument("--eps-mu", type=float, help="TADPO: clip of rho from above, 1 + eps_mu (default 0.5)")
    g.add_argument("--lr", type=float, help="learning rate (default 3e-4 for ppo, ppo-bc, tadpo, dagger)")
    g.add_argument("--set", action="append", metavar="KEY=VALUE", help="any other algorithm option (repeatable)")
    g.add_argument("--net", action="append", metavar="KEY=VALUE", help="network option, e.g. hidden=128")
    g.add_argument("--checkpoint-dir", help="where latest.pt goes (default runs/RUN)")
    g.add_argument("--resume", action="store_true", help="continue from CHECKPOINT_DIR/latest.pt")
    g.add_argument("--init-from", metavar="CKPT", default="", help="start from the weights and version of a policy "
                   "checkpoint (e.g. `tadpo export --policy-only`) with a fresh optimizer; not with --resume")
    g.add_argument("--max-message-mb", type=float, default=256.0,
                   help="reject incoming messages larger than this (default 256 MiB)")


def algo_options(args: argparse.Namespace, extra_set: list[str] | tuple[str, ...] = ()) -> dict:
    """The algorithm's options: the --set items, then ``extra_set``, then --p / --eps-mu / --lr, which win."""
    options = parse_kv([*(args.set or []), *extra_set], "--set")
    for name in ("p", "eps_mu", "lr"):
        value = getattr(args, name)
        if value is not None:
            options[name] = float(value)  # as the flag's type=float reads it (a --config file's 1 included)
    return options


def learner_config_from_args(args: argparse.Namespace, session, extra_set: list[str] | tuple[str, ...] = (),
                             init_from: str | None = None) -> LearnerConfig:
    from protocol.codec import Limits

    return LearnerConfig(
        **config_values(args, LearnerConfig), run=args.run, algo_options=algo_options(args, extra_set),
        net=parse_kv(args.net, "--net"), checkpoint_dir=args.checkpoint_dir or f"runs/{args.run}",
        resume=args.resume, init_from=args.init_from if init_from is None else init_from,
        seed=args.seed, session=session, limits=Limits(max_message_bytes=int(args.max_message_mb * 2**20)),
    )


def add_actor_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("actor")
    add_config_args(g, ActorConfig)  # --num-envs, --chunk-steps, --teacher-bootstrap, --teacher-horizon
    g.add_argument("--gamma", type=float, default=None, help="deprecated: the learner's gamma (`--set gamma=G`) "
                   "reaches the actors with its weights; given here, it is kept over the learner's (default 0.99)")
    g.add_argument("--env-kwarg", action="append", metavar="KEY=VALUE", help="passed to gymnasium.make")
    g.add_argument("--dagger-beta0", type=float, default=None, help="deprecated, use the learner's `--set beta0=B`, "
                   "which reaches the students with the weights: probability of executing the labeller's action at "
                   "version 0 (default 1; 0: the policy always drives)")
    g.add_argument("--dagger-decay", type=float, default=None, help="deprecated, use the learner's "
                   "`--set beta_decay=D`: DAgger students' beta = beta0 * decay ** version (default 0.9)")


# the actor flags that the learner's weights now carry: actor field -> (flag, the learner's option)
DEPRECATED_ACTOR_FLAGS = {"gamma": ("--gamma", "gamma"), "dagger_beta0": ("--dagger-beta0", "beta0"),
                          "dagger_decay": ("--dagger-decay", "beta_decay")}


def pinned_actor_hparams(args: argparse.Namespace) -> dict[str, float]:
    """The deprecated actor flags given (they win over the learner's values, as before), each with a warning."""
    out = {}
    for name, (flag, option) in DEPRECATED_ACTOR_FLAGS.items():
        value = getattr(args, name)
        if value is not None:
            log.warning("%s is deprecated (kept for one release): the learner's `--set %s=...` reaches the actors "
                        "with its weights; %s=%s given here is kept over it", flag, option, name, value)
            out[name] = float(value)
    return out


def actor_teacher(args: argparse.Namespace) -> str | None:
    """``--labeller`` is a student's DAgger labeller; ``--teacher`` on a student still means it, with a warning."""
    labeller = getattr(args, "labeller", None)
    if args.role == "student" and args.teacher and not labeller:
        log.warning("--teacher on a student is deprecated (kept for one release): use --labeller %s", args.teacher)
        return args.teacher
    if labeller and args.role != "student":
        raise SystemExit("tadpo actor: --labeller is for students; a teacher actor takes --teacher")
    return labeller or args.teacher


def actor_config_from_args(args: argparse.Namespace) -> ActorConfig:
    """`tadpo actor`'s config: its flags unpacked, the deprecated ones pinned (with their warning)."""
    pinned = pinned_actor_hparams(args)
    return ActorConfig(
        **config_values(args, ActorConfig), env_id=args.env, role=args.role, actor_id=args.id or f"{args.role}-0",
        run=args.run, seed=args.seed, env_kwargs=parse_kv(args.env_kwarg, "--env-kwarg"), teacher=actor_teacher(args),
        max_steps=args.max_steps, weights_timeout_s=args.weights_timeout, wait_for_weights=args.wait_for_weights,
        session=session_config_from_args(args, listens=False), pinned=tuple(pinned), **pinned,
    )


def add_fleet_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("fleet")
    add_config_args(g, FleetConfig)  # --students, --teachers, --teacher, --duration, --hang-timeout, ...
    g.add_argument("--endpoint", default=default_endpoint(), help=f"learner endpoint (default {endpoint_help()})")


# `tadpo run`'s deprecated flags: each goes to the learner's algorithm options, which reach the actors with the weights
RUN_DEPRECATED = (("--gamma", "gamma", "--set gamma=G"), ("--dagger-beta0", "dagger_beta0", "--set beta0=B"),
                  ("--dagger-decay", "dagger_decay", "--set beta_decay=D"))


def forwarded_beta(args: argparse.Namespace) -> list[str]:
    """The deprecated ``--dagger-beta0`` / ``--dagger-decay`` of `tadpo run` become the learner's ``--set beta0`` /
    ``beta_decay`` (a ``--set`` given wins): the students then get them with the weights, and the learner reports
    the beta they drive by."""
    if args.algo != "dagger":
        return []
    given = set(parse_kv(args.set, "--set"))
    pairs = (("beta0", args.dagger_beta0), ("beta_decay", args.dagger_decay))
    return [f"{key}={value}" for key, value in pairs if value is not None and key not in given]


def run_configs(args: argparse.Namespace) -> tuple[FleetConfig, LearnerConfig, ActorConfig]:
    """`tadpo run`'s command line unpacked, once: the fleet's config, its learner's and the config its actors share
    (deploy/supervisor.py derives each actor's from it)."""
    for flag, name, instead in RUN_DEPRECATED:
        if getattr(args, name) is not None:
            log.warning("%s is deprecated (kept for one release): use %s, the learner's, which reaches the actors "
                        "with its weights", flag, instead)
    try:
        fleet = FleetConfig(**config_values(args, FleetConfig), endpoint=args.endpoint, log_level=args.log_level)
    except ValueError as err:
        raise SystemExit(f"tadpo run: {err}") from None
    # --resume continues the run that a recipe's init_from started: the checkpoint wins over the weights it began from
    learner = learner_config_from_args(args, listener_config(fleet.endpoint), extra_set=forwarded_beta(args),
                                       init_from="" if args.resume else args.init_from)
    if learner.algo == "dagger" and not fleet.teacher:
        raise SystemExit("tadpo run --algo dagger: needs --teacher CKPT|mppi (the students' labeller)")
    if fleet.labeller and learner.algo == "dagger":
        raise SystemExit("tadpo run --algo dagger: its labeller is --teacher; --labeller is for the other algos")
    if args.teacher_recovery and demo_roots(fleet.teacher) is not None and not fleet.labeller:
        raise SystemExit("tadpo run --teacher-recovery: recorded drives (demos:DIR) are replayed, not driven; the flag "
                         "then serves a students' --labeller, and there is none")
    if args.label_abstain_pinned and (learner.algo == "dagger" or not fleet.labeller):
        raise SystemExit("tadpo run --label-abstain-pinned: TADPO's label term (--labeller CKPT, --set label_coef=C) "
                         "reads the weights; " + ("DAgger's aggregate does not" if learner.algo == "dagger"
                                                  else "there is no --labeller"))
    if fleet.labeller and not learner.algo_options.get("label_coef"):
        log.warning("tadpo run --labeller %s: the students label every state, but no --set label_coef=C uses the "
                    "labels", fleet.labeller)
    if learner.wandb:  # here, not in the learner child: the supervisor would restart it until it gave up
        from learner.record import WandbMissing, require_wandb

        try:
            require_wandb()
        except WandbMissing as err:
            raise SystemExit(f"tadpo run: {err}") from None
    # a deprecated --gamma, and no --set gamma, is kept by the teacher actors over the learner's, as before
    pinned = {"gamma": float(args.gamma)} if args.gamma is not None and "gamma" not in learner.algo_options else {}
    actor = ActorConfig(**config_values(args, ActorConfig), env_id=args.env, run=args.run, seed=args.seed,
                        env_kwargs=parse_kv(args.env_kwarg, "--env-kwarg"), session=member_config(fleet.endpoint),
                        pinned=tuple(pinned), **pinned)
    return fleet, learner, actor


def write_fleet_options(args: argparse.Namespace, directory: str) -> Path:
    """RUN_DIR/fleet.json: `tadpo run`'s options after --config (students, teachers, envs per actor, chunk steps...),
    beside the learner's config.json: what the fleet around the learner was, which the learner never sees."""
    Path(directory).mkdir(parents=True, exist_ok=True)
    options = {k: v for k, v in sorted(vars(args).items()) if not k.startswith("_") and k != "func"}
    path = Path(directory) / "fleet.json"
    path.write_text(json.dumps({"options": options, "argv": sys.argv, "started": time.time()}, indent=1,
                               default=str) + "\n")
    return path


def add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.json", help="option values from a JSON file (flags given here win)")
    add_run_arg(p)
    p.add_argument("--env", default=DEFAULT_ENV, help=f"gymnasium env id (default {DEFAULT_ENV})")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--log-level", default="INFO", help="DEBUG, INFO, WARNING (default INFO)")


# --- handlers --------------------------------------------------------------------------------------------------


def cmd_learner(args: argparse.Namespace) -> int:
    apply_config_file(args)
    setup_logging(args.log_level)
    from actors.envs import EnvError
    from deploy.process import CONFIG_EXIT, heap_for_large_blocks, process_hooks
    from learner.checkpoint import CheckpointError
    from learner.record import WandbMissing
    from learner.service import run_learner

    heap_for_large_blocks()  # an update's image blocks from the heap, not a page fault per page (deploy/process.py)
    import torch

    # denormal floats (they arise inside the update of a long-trained policy) take a slow path on x86: flushed to
    # zero, an update of the demos-rbc-long s0 policy took 18 % less CPU (docs/BENCHMARKS.md)
    torch.set_flush_denormal(True)
    session = session_config_from_args(args, listens=True)
    try:
        env_kwargs = parse_kv(getattr(args, "env_kwarg", None), "--env-kwarg")
        spec = env_policy_spec(args.env, env_kwargs)
        hooks = process_hooks("learner/0", args.heartbeat)
        return run_learner(learner_config_from_args(args, session), spec, args.env, hooks,
                           world=env_kwargs.get("config"))
    # nothing to resume from: say so, never start afresh; --wandb without wandb: say how to install it; an env that
    # cannot be made: say why (the supervisor does not restart a member that exits so)
    except (CheckpointError, FileNotFoundError, WandbMissing, EnvError) as err:
        log.error("tadpo learner: %s", err)
        return CONFIG_EXIT


def cmd_actor(args: argparse.Namespace) -> int:
    apply_config_file(args)
    setup_logging(args.log_level)
    from actors.envs import EnvError
    from deploy.process import CONFIG_EXIT

    try:
        return _run_actor(args)
    except EnvError as err:  # the same on every restart: the supervisor gives up at once on CONFIG_EXIT
        log.error("tadpo actor: %s", err)
        return CONFIG_EXIT


def _run_actor(args: argparse.Namespace) -> int:
    from actors.worker import run_actor
    from deploy.process import fix_mmap_threshold, process_hooks

    fix_mmap_threshold()  # an actor runs for hours: its heap must not fragment (deploy/process.py)
    cfg = actor_config_from_args(args)
    name = f"{cfg.role}/{cfg.actor_id}"
    if cfg.role == "teacher" and (roots := demo_roots(cfg.teacher)) is not None:  # recorded drives: no env, no policy
        from teacher.pool import run_demo_pool

        return run_demo_pool(cfg, roots, hooks=process_hooks(name, args.heartbeat))
    return run_actor(cfg, teacher_for_actor(cfg), process_hooks(name, args.heartbeat), override_for_actor(cfg))


def override_for_actor(cfg: ActorConfig) -> object | None:
    """A student's override: the pinned-car recovery with ``student_recovery`` (teacher/ builds it; actors/ only
    drives with it)."""
    if cfg.role != "student" or not cfg.student_recovery:
        return None
    from teacher.recovery import RecoveryOverride

    return RecoveryOverride(cfg.num_envs)


def teacher_for_actor(cfg: ActorConfig) -> object | None:
    """A teacher actor's mu or a student's DAgger labeller when it is more than the checkpoint that actors/ loads
    itself: a planner or the pure pursuit (teacher.teachers.NAMED_TEACHERS), any teacher behind the pinned-car
    recovery (``teacher_recovery``; a student without a labeller has nothing to put it in front of), or a student's
    labeller that abstains where its car is pinned (``label_abstain_pinned``)."""
    from teacher.teachers import NAMED_TEACHERS, make_named_teacher  # teacher/ may import actors/, not the reverse

    teacher = None
    if cfg.teacher in NAMED_TEACHERS:
        teacher = make_named_teacher(cfg.teacher, num_envs=cfg.num_envs, seed=cfg.seed)
    abstain = cfg.label_abstain_pinned and cfg.teacher and cfg.role == "student"
    if cfg.teacher_recovery and cfg.teacher and not abstain:
        from actors.policy_teacher import CheckpointTeacher
        from teacher.recovery import RecoveringTeacher

        teacher = RecoveringTeacher(teacher or CheckpointTeacher(cfg.teacher, cfg.teacher_std), cfg.num_envs)
    if abstain:
        from actors.policy_teacher import CheckpointTeacher
        from teacher.recovery import AbstainingLabeller

        teacher = AbstainingLabeller(teacher or CheckpointTeacher(cfg.teacher, cfg.teacher_std), cfg.num_envs)
    return teacher


def cmd_run(args: argparse.Namespace) -> int:
    apply_config_file(args)
    setup_logging(args.log_level)
    from deploy.supervisor import run_fleet

    fleet, learner, actor = run_configs(args)
    write_fleet_options(args, learner.checkpoint_dir)
    return run_fleet(fleet, learner, actor)


def cmd_scale(args: argparse.Namespace) -> int:
    from protocol.member import send_control
    from protocol.session import open_session

    if args.students is None and args.teachers is None:
        raise SystemExit("tadpo scale: give --students N and/or --teachers M")
    fleet_args = {k: v for k, v in (("students", args.students), ("teachers", args.teachers)) if v is not None}
    if any(v < 0 for v in fleet_args.values()):
        raise SystemExit("tadpo scale: counts must be >= 0")
    with open_session(session_config_from_args(args, listens=False)) as session:
        matched = send_control(session, args.run, "supervisor", "scale", fleet_args, sender="tadpo-scale")
    if not matched:
        print(f"tadpo scale: no supervisor of run {args.run!r} is listening (is `tadpo run --run {args.run}` up and "
              f"reachable at {session_config_from_args(args, listens=False).connect}?)")
        return 1
    print(f"asked the supervisor of run {args.run!r} to scale to {fleet_args}")
    return 0


def cmd_set(args: argparse.Namespace) -> int:
    from protocol.member import send_control
    from protocol.session import open_session

    values = parse_kv(args.values, "value")
    with open_session(session_config_from_args(args, listens=False)) as session:
        if not send_control(session, args.run, "learner", "set", values, sender="tadpo-set"):
            print(f"tadpo set: no learner of run {args.run!r} is listening")
            return 1
    print(f"asked the learner of run {args.run!r} to set {values}")
    return 0


def cmd_monitor(args: argparse.Namespace) -> int:
    from deploy.monitor import run_monitor

    return run_monitor(args)


def cmd_router(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    from deploy.process import sigterm_event
    from protocol.session import open_session

    args.mode = "router"
    cfg = session_config_from_args(args, listens=True)  # TLS flags and $TADPO_ENDPOINT like every process
    stop = sigterm_event()
    with open_session(cfg):
        print(f"zenoh router listening on {', '.join(cfg.listen)}; Ctrl-C to stop", flush=True)
        try:
            while not stop.wait(1.0):
                pass
        except KeyboardInterrupt:
            pass
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    setup_logging(args.log_level)
    from deploy.demo import run_demo

    return run_demo(args)


# --- parsers ---------------------------------------------------------------------------------------------------


def register(sub: argparse._SubParsersAction) -> None:
    _add_learner(sub)
    _add_actor(sub)
    _add_run(sub)
    _add_scale_and_set(sub)
    _add_monitor(sub)
    _add_router_and_demo(sub)


def _add_learner(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("learner", help="run the learner service", description=(
        "The learner: receives rollout and teacher chunks over Zenoh, trains, publishes a new weights version after "
        "each update (cached for late joiners), publishes stats about once a second, checkpoints atomically."))
    add_common(p)
    add_learner_args(p)
    p.add_argument("--env-kwarg", action="append", metavar="KEY=VALUE", help="passed to gymnasium.make")
    add_heartbeat_arg(p)
    add_session_args(p, listens=True)
    p.set_defaults(func=cmd_learner)


def _add_actor(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("actor", help="run one actor process (student or teacher)", description=(
        "An actor: steps E environments, runs the policy locally batched over them, sends chunks of T steps with "
        "the policy version and behaviour log-probs, picks up new weights between chunks, reports episodes."))
    add_common(p)
    p.add_argument("--role", choices=("student", "teacher"), default="student", help="default student")
    p.add_argument("--id", help="actor id, unique in the run (default ROLE-0)")
    p.add_argument("--teacher", metavar=TEACHER_METAVAR,
                   help="teacher role: a teacher policy checkpoint, a planner (mu = Gaussian around its action), "
                        "pursuit (the scripted pure pursuit on the student's own view, std 0.25), or "
                        "demos:DIR[,DIR...], recorded drives (`tadpo teacher record`) streamed as teacher chunks "
                        "(several directories are one pool); on a student, a deprecated spelling of --labeller")
    p.add_argument("--labeller", metavar=LABELLER_METAVAR,
                   help="student role: a DAgger labeller (every state labelled, beta-mixed driving; pursuit: the "
                        "scripted pure pursuit, on the student's own view)")
    p.add_argument("--wait-for-weights", action="store_true",
                   help="wait for the learner's first weights even when the rollout needs no network (a teacher with "
                        "exact returns): its actor hyper-parameters (gamma) come with them")
    p.add_argument("--max-steps", type=int, default=0, help="stop after this many env steps (default 0: never)")
    p.add_argument("--weights-timeout", type=float, default=300.0,
                   help="seconds to wait for first weights (default 300)")
    add_actor_args(p)
    add_heartbeat_arg(p)
    add_session_args(p, listens=False)
    p.set_defaults(func=cmd_actor)


def _add_run(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="start a local fleet: learner + S students + M teachers, supervised",
                       description=(
        "The embedded fleet on one machine: starts the learner and S student and M teacher actors as supervised "
        "processes, prefixes their logs, restarts a dead process with backoff, applies `tadpo scale`, and stops "
        "everything on Ctrl-C with a final checkpoint."))
    add_common(p)
    add_learner_args(p)
    add_actor_args(p)
    add_fleet_args(p)
    p.set_defaults(func=cmd_run)


def _add_scale_and_set(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("scale", help="change the number of actors of a running `tadpo run`",
                       description="Sends a scale command on tadpo/RUN/control/supervisor; the learner keeps training.")
    add_run_arg(p, what="run name")
    p.add_argument("--students", type=int, help="new number of student actors")
    p.add_argument("--teachers", type=int, help="new number of teacher actors")
    add_session_args(p, listens=False)
    p.set_defaults(func=cmd_scale)

    p = sub.add_parser("set", help="change learner hyper-parameters live (p, eps_mu, lr)",
                       description="Sends `set` on tadpo/RUN/control/learner, e.g. `tadpo set p=0.3 eps_mu=0.5`.")
    p.add_argument("values", nargs="+", metavar="KEY=VALUE")
    add_run_arg(p, what="run name")
    add_session_args(p, listens=False)
    p.set_defaults(func=cmd_set)


def _add_monitor(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("monitor", help="watch a fleet live (terminal view or JSON lines)", description=(
        "A live view built only from Zenoh subscribers: processes alive per role, each actor's env steps/s and "
        "policy lag, learner iteration, samples/s, losses, drops and rejects, recent episodes (sr and cp per task "
        "category). Works from any machine that can reach the fleet (--connect tcp/HOST:7447)."))
    add_run_arg(p, what="run name")
    p.add_argument("--json", action="store_true", help="print one JSON line a second instead of the view")
    p.add_argument("--interval", type=float, default=1.0, help="refresh period in seconds (default 1)")
    p.add_argument("--count", type=int, default=0, help="stop after this many refreshes (0: never)")
    p.add_argument("--episodes", metavar="FILE", help="append every episode report (role, actor, version, task, "
                   "category, return, sr, cp, ...) to FILE as one JSON line: a training log")
    p.add_argument("--web", type=int, metavar="PORT", help="serve the view as a web page on PORT (learning curves, "
                   "actors, losses; open http://HOST:PORT/) instead of drawing it in the terminal")
    p.add_argument("--camera", metavar="ACTOR", help="with --web: show this actor's car live (e.g. student-0; it "
                   "renders about 5 frames a second while the page's monitor runs, nothing otherwise)")
    p.add_argument("--web-host", default="127.0.0.1", help="address the page listens on (default 127.0.0.1; "
                   "0.0.0.0 to show it to other machines)")
    add_session_args(p, listens=False)
    p.set_defaults(func=cmd_monitor)


def _add_router_and_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a Zenoh router for multi-machine topologies",
                       description="A Zenoh session in router mode; fleet processes --connect to it.")
    p.add_argument("--log-level", default="INFO")
    add_session_args(p, listens=True)  # --mode is ignored: a router is a router
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("demo", help="run a short local fleet end to end and print what happened",
                       description="A short `tadpo run` with a monitor, then a summary of versions, episodes, "
                                   "throughput and rejects.")
    p.add_argument("--env", help="env id (default: the off-road world when present, else Pendulum-v1)")
    p.add_argument("--algo", choices=ALGORITHM_NAMES, help="default: tadpo with an MPPI teacher on the off-road world, "
                                                  "ppo on a Gymnasium task")
    p.add_argument("--students", type=int, default=2, help="student actors (default 2)")
    p.add_argument("--teachers", type=int, help="MPPI teacher actors (default 1 with tadpo, else 0)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds of training (default 60)")
    p.add_argument("--run", default="demo")
    p.add_argument("--log-level", default="WARNING")
    p.set_defaults(func=cmd_demo)
