"""`tadpo run`'s own configuration: the processes the supervisor keeps running around the learner and how it watches
them. The learner's and the actors' options are LearnerConfig's and ActorConfig's; the supervisor gets all three."""

from __future__ import annotations

from dataclasses import dataclass

from actors.config import demo_roots
from protocol.options import option
from protocol.session import DEFAULT_ENDPOINT

LABELLER_METAVAR = "CKPT|mppi|cem|mppi-dense|pursuit"  # teacher.teachers.NAMED_TEACHERS or a checkpoint
TEACHER_METAVAR = f"{LABELLER_METAVAR}|demos:DIR"


@dataclass
class FleetConfig:
    """A local fleet: learner + ``students`` student actors + ``teachers`` teacher actors, supervised."""

    students: int = option(2, "student actors")
    teachers: int = option(0, "teacher actors")
    teacher: str = option("", "teacher actors' mu: a policy checkpoint, a planner or demos:DIR[,DIR...], recorded "
                          "drives (needed when --teachers > 0); with --algo dagger, the students' labeller (mppi-dense:"
                          " MPPI + PID along the dense waypoints)", metavar=TEACHER_METAVAR)
    labeller: str = option("", "students' labeller under any --algo but dagger (which takes --teacher): a policy "
                           "checkpoint or a planner that labels every student state with its action on the teacher "
                           "view, or pursuit, the scripted pure pursuit on the student's own view, for the learner's "
                           "label term (tadpo: --set label_coef=C); it never drives", metavar=LABELLER_METAVAR)
    teacher_num_envs: int = option(0, "environments per teacher actor (0: --num-envs)")
    teacher_env: str = option("", "env id of the teacher actors (none: --env with -student -> -teacher)")
    duration: float = option(0.0, "stop the fleet after this many seconds (0: never)")
    hang_timeout: float = option(60.0, "a process whose stats stop for this many seconds is killed and restarted")
    max_restarts: int = option(5, "a process that dies more than this many times within 5 minutes is given up on")
    # the learner listens here and the actors connect here; its flag is hand-written beside the generated ones
    # because its default is $TADPO_ENDPOINT as it is when the command line is parsed
    endpoint: str = DEFAULT_ENDPOINT
    log_level: str = "INFO"  # the children's --log-level

    def __post_init__(self) -> None:
        if self.students < 0 or self.teachers < 0 or self.teacher_num_envs < 0:
            raise ValueError("students, teachers and teacher_num_envs must be >= 0")
        if self.teachers > 0 and not self.teacher:
            raise ValueError("--teachers > 0 needs --teacher CKPT (a teacher policy checkpoint)")
        if demo_roots(self.labeller) is not None:
            raise ValueError("--labeller must label states it has not seen: a checkpoint or a planner, not demos:DIR")

    def teacher_env_for(self, student_env: str) -> str:
        """The teacher actors' env: --teacher-env, else the students' with -student -> -teacher (the privileged
        view of the same world)."""
        return self.teacher_env or student_env.replace("-student", "-teacher")
