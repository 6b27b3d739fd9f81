"""The teacher: planners (MPPI, CEM) over a calibrated vehicle model, a PID path tracker, planner teachers for
teacher actors, and dense waypoints from non-real-time MPPI.

Modules, in reading order:
- ``model``: kinematic bicycle with throttle response, steering lag, slope and traction, batched in torch;
  ``calibration.json`` holds its parameters fitted against MuJoCo (``calibrate``, `tadpo teacher calibrate`).
- ``cost``: a task's cost map (inflated obstacles, slope, roughness, sand, geodesic route cost-to-go per waypoint)
  and the off-road trajectory cost.
- ``planners``: ``MPPI`` and ``CEM`` (same model and cost), ``Plan``.
- ``pid``: ``PIDTracker`` (the "+ PID" of Table 6.1).
- ``controllers``: the budgets (real-time / non-real-time) and ``PlannerController`` (planner + PID bound to an env,
  with a recovery that backs a pinned car out of a contact the model cannot see).
- ``teachers``: ``make_planner_teacher`` for `tadpo actor --role teacher --teacher mppi|cem`.
- ``dense``: dense waypoints from closed-loop MPPI drives (`tadpo teacher dense`); ``tasks/`` holds the result.
- ``evaluate``: Table 6.1 rows for the planners (`tadpo teacher eval`).
- ``recipes/ppo_teacher.json``: the PPO teacher recipe for `tadpo run --config`; ``checkpoints/`` holds the teacher it
  trained (``ppo_teacher.pt``, policy only), its resume checkpoint, training log and run record (docs/RESULTS.md).

Planners are privileged: they read the simulator's true car state and the task's terrain, as a teacher may.
"""
