"""Message schemas: every kind, its fields, their types, dtypes and shapes, as data.

One table drives encoding checks, decoding validation and docs/PROTOCOL.md, so the three cannot drift apart.

Shape patterns name their dimensions. Within one message a name binds once: every field whose pattern says ``T`` has
the same ``T``. ``...`` matches any number of trailing dimensions (observation fields). ``T`` is steps per chunk,
``E`` environments per actor, ``A`` action dimensions.
"""

from __future__ import annotations

from dataclasses import dataclass

SCHEMA_VERSION = 1

FLOAT_DTYPES = ("float16", "float32", "float64")
INT_DTYPES = ("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32")
ALLOWED_DTYPES = (*FLOAT_DTYPES, *INT_DTYPES, "bool")


@dataclass(frozen=True)
class Field:
    """One field of a message.

    type: "int" | "float" | "str" | "bool" | "array" | "arrays" (map of str -> array) | "floats" (map of
    str -> number) | "scalars" (map of str -> int, float, str or bool) | "map" (free-form map of plain values).
    """

    name: str
    type: str
    doc: str
    dtypes: tuple[str, ...] = ()
    shape: tuple[str, ...] = ()
    finite: bool = False
    required: bool = True
    choices: tuple[str, ...] = ()


_OBS_DTYPES = ("uint8", "float32", "float64", "float16", "int8", "int16", "int32", "bool")
F32 = ("float32",)
BOOL = ("bool",)

_COMMON_ROLLOUT = (
    Field("actor", "str", "sender id, unique within the run (e.g. `student-0`)"),
    Field("seq", "int", "chunk sequence number of this actor, from 0, +1 per chunk"),
    Field("version", "int", "policy version that produced every sample of the chunk"),
    Field("obs", "arrays", "observation fields, each [T, E, ...]; images uint8 channels-first",
          dtypes=_OBS_DTYPES, shape=("T", "E", "..."), finite=True),
    Field("actions", "array", "actions as sampled (before any clipping to the action space)",
          dtypes=F32, shape=("T", "E", "A"), finite=True),
    Field("rewards", "array", "reward of each step (student's reward)", dtypes=F32, shape=("T", "E"), finite=True),
    Field("terminated", "array", "episode ended by the task (no bootstrap)", dtypes=BOOL, shape=("T", "E")),
    Field("truncated", "array", "episode cut by a limit (bootstrap from trunc_values)", dtypes=BOOL,
          shape=("T", "E")),
)

KINDS: dict[str, tuple[Field, ...]] = {
    "rollout": (
        *_COMMON_ROLLOUT,
        Field("logp", "array", "behaviour log-prob of each action under the policy of `version`",
              dtypes=F32, shape=("T", "E"), finite=True),
        Field("values", "array", "behaviour critic V(s_t)", dtypes=F32, shape=("T", "E"), finite=True),
        Field("trunc_values", "array", "V(final obs) where truncated, else 0", dtypes=F32, shape=("T", "E"),
              finite=True),
        Field("bootstrap_values", "array", "V(s_T): value of the observation after the last step",
              dtypes=F32, shape=("E",), finite=True),
        Field("teacher_mean", "array", "DAgger labels: teacher's action mean on these states", dtypes=F32,
              shape=("T", "E", "A"), finite=True, required=False),
        Field("teacher_std", "array", "DAgger labels: teacher's action std on these states", dtypes=F32,
              shape=("T", "E", "A"), finite=True, required=False),
        Field("label_weight", "array", "each label's weight (0: the labeller abstained there; absent: all 1)",
              dtypes=F32, shape=("T", "E"), finite=True, required=False),
    ),
    "teacher": (
        *_COMMON_ROLLOUT,
        Field("logp_mu", "array", "log mu(a | s_mu): teacher log-prob of its action on its own view",
              dtypes=F32, shape=("T", "E"), finite=True),
        Field("mu_mean", "array", "teacher Gaussian mean", dtypes=F32, shape=("T", "E", "A"), finite=True),
        Field("mu_std", "array", "teacher Gaussian std (> 0)", dtypes=F32, shape=("T", "E", "A"), finite=True),
        Field("returns", "array", "R: discounted return of the teacher trajectory under the student's reward",
              dtypes=F32, shape=("T", "E"), finite=True),
        Field("recovery", "array", "the step's mu is the pinned-car recovery's (`teacher_recovery`), not the "
              "teacher policy's", dtypes=BOOL, shape=("T", "E"), required=False),
    ),
    "weights": (
        Field("version", "int", "policy version, +1 per learner update; 0 = initial weights"),
        Field("params", "arrays", "named parameters and buffers (torch state_dict names)",
              dtypes=FLOAT_DTYPES + INT_DTYPES, shape=("...",), finite=True),
        Field("spec", "map", "policy spec: observation fields, action size and bounds (see PolicySpec)"),
        Field("net", "map", "network config the params belong to"),
        Field("algo", "str", "learner algorithm (ppo, tadpo, ppo-bc, dagger, trivial)"),
        Field("time", "float", "publisher wall clock, seconds since the epoch"),
        Field("actor_hparams", "floats", "hyper-parameters the actors apply, the learner's own values so that the two "
              "cannot disagree: gamma (teacher returns R), dagger_beta0, dagger_decay, dagger_beta_min (DAgger's "
              "mixing schedule); a name absent here keeps the actor's default", required=False),
    ),
    "stats": (
        Field("role", "str", "learner | student | teacher | supervisor"),
        Field("id", "str", "process id within its role"),
        Field("time", "float", "wall clock, seconds since the epoch"),
        Field("version", "int", "policy version this process holds (learner: latest published)"),
        Field("values", "floats", "named figures (see docs/PROTOCOL.md for the names each role sends)"),
    ),
    "episode": (
        Field("role", "str", "student | teacher"),
        Field("id", "str", "actor id"),
        Field("time", "float", "wall clock"),
        Field("version", "int", "policy version that drove the episode's last step"),
        Field("env", "str", "environment id"),
        Field("task", "str", "task id ('' when the env has none)"),
        Field("category", "str", "task category ('' when the env has none)"),
        Field("ret", "float", "undiscounted episode return"),
        Field("length", "int", "steps"),
        Field("terminated", "bool", "ended by the task (true) or cut by a limit (false)"),
        Field("metrics", "floats", "env metrics: sr, cp, ms and reward-term sums when the env reports them"),
    ),
    "control": (
        Field("target", "str", "learner | supervisor | actors | all"),
        Field("command", "str", "what to do",
              choices=("scale", "set", "pause", "resume", "checkpoint", "stop")),
        Field("args", "scalars", "command arguments, e.g. scale: students, teachers; set: p, eps_mu, lr"),
        Field("sender", "str", "who sent it"),
        Field("time", "float", "wall clock"),
    ),
    "act": (
        Field("obs", "arrays", "ONE observation (no batch axis), each field as the env gives it, for `tadpo serve`",
              dtypes=_OBS_DTYPES, shape=("...",), finite=True),
    ),
    "action": (
        Field("action", "array", "the policy's mode action for that observation, clipped to the action box",
              dtypes=F32, shape=("A",), finite=True),
        Field("version", "int", "policy version that answered"),
        Field("infer_ms", "float", "server-side inference time"),
    ),
}


def field_map(kind: str) -> dict[str, Field]:
    return {f.name: f for f in KINDS[kind]}
