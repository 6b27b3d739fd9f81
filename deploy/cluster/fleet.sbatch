#!/usr/bin/env bash
# A tadpo fleet as one Slurm job: the learner on the first node, actors as one job step over all nodes.
#   sbatch --nodes=3 deploy/cluster/fleet.sbatch
#   sbatch --nodes=3 --export=ALL,STUDENTS=6,TEACHERS=1,BASE_SEED=7 deploy/cluster/fleet.sbatch
# Submit from a directory every node sees (the checkpoints go to runs/RUN there): a requeued job may put its
# learner on another node, which resumes from the same files. docs/DEPLOY.md has the walkthrough; `make lint`
# runs shellcheck on this file.
#
# Near the time limit Slurm signals this script (--signal), which asks every step to stop: the learner writes its
# final checkpoint, and the job is requeued to continue with --resume. Set TADPO_TLS_CA / _CERT / _KEY before sbatch
# for mutual TLS (the certificate must name the first node as the others reach it).
#SBATCH --job-name=tadpo
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=8
#SBATCH --time=12:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --requeue
#SBATCH --open-mode=append
set -euo pipefail

STUDENTS=${STUDENTS:-4}  # student actors per node
TEACHERS=${TEACHERS:-2}  # teacher actors per node
TEACHER=${TEACHER:-mppi}
ENV_ID=${ENV_ID:-tadpo/OffRoad-hybrid-student-v0}
PORT=${PORT:-7447}
# the learner shares the first node with its actors: it gets the cores they leave
LEARNER_THREADS=${LEARNER_THREADS:-$(( SLURM_CPUS_PER_TASK > STUDENTS + TEACHERS + 1 ? SLURM_CPUS_PER_TASK - STUDENTS - TEACHERS : 1 ))}
# no `| head -n 1`: head leaves early, scontrol gets SIGPIPE, and pipefail ends the job (exit 141, seen in tests/deploy/test_cluster_files.py)
mapfile -t NODES < <(scontrol show hostnames "$SLURM_JOB_NODELIST")
LEARNER_HOST=${NODES[0]}
SCHEME=tcp
if [ -n "${TADPO_TLS_CA:-}" ]; then SCHEME=tls; fi
# every step reads these (srun passes the environment on): the actors need no --run or --connect
export TADPO_RUN=${TADPO_RUN:-slurm-$SLURM_JOB_ID}  # the job id survives a requeue: the same run continues
export TADPO_ENDPOINT=$SCHEME/$LEARNER_HOST:$PORT
export STUDENTS TEACHERS TEACHER ENV_ID OMP_NUM_THREADS=1
CKPT_DIR=${CKPT_DIR:-runs/$TADPO_RUN}
# Seeds come from the job: the same job id (or BASE_SEED) gives the same seeds, and nodes, actors and requeues each
# get their own. Kept under 2**31, which every seeding API takes.
export JOB_SEED=$(( (${BASE_SEED:-$SLURM_JOB_ID} % 10000) * 100000 + ${SLURM_RESTART_COUNT:-0} % 10 * 10000 ))

# shellcheck disable=SC2329  # run by the actor step's `bash -c node_actors`
node_actors() {  # one node's actors (one task per node): ids carry the node name, seeds its index
  local node i
  node=$(hostname -s)
  for ((i = 0; i < STUDENTS; i++)); do
    tadpo actor --role student --id "student-$node-$i" --env "$ENV_ID" \
      --seed $((JOB_SEED + SLURM_NODEID * 100 + i)) &
  done
  for ((i = 0; i < TEACHERS; i++)); do
    tadpo actor --role teacher --teacher "$TEACHER" --wait-for-weights --id "teacher-$node-$i" \
      --env "${ENV_ID/-student/-teacher}" --seed $((JOB_SEED + SLURM_NODEID * 100 + 50 + i)) &
  done
  wait
}
export -f node_actors

REQUEUE=0
# shellcheck disable=SC2329  # run by the trap
on_time_limit() {  # every step's tasks get SIGTERM (not this script); the learner then checkpoints and exits
  echo "tadpo: time limit near: stopping the fleet for a final checkpoint, then requeueing" >&2
  REQUEUE=1 INTERRUPTED=1
  scancel --signal=TERM "$SLURM_JOB_ID"
}
trap on_time_limit USR1

RESUME=()
if [ -f "$CKPT_DIR/latest.pt" ]; then RESUME=(--resume); fi
# --overlap: the actor step shares the learner's node; without it (Slurm >= 20.11) that step waits for the learner
srun --overlap --nodes=1 --ntasks=1 -w "$LEARNER_HOST" tadpo learner --env "$ENV_ID" --algo tadpo --p 0.5 \
  --listen "$SCHEME/0.0.0.0:$PORT" --checkpoint-dir "$CKPT_DIR" --seed "$JOB_SEED" \
  --torch-threads "$LEARNER_THREADS" ${RESUME[@]+"${RESUME[@]}"} &  # (an empty array trips set -u before bash 4.4)
LEARNER_PID=$!

# ready when its liveliness token is seen at the endpoint the actors use, not after a guessed sleep
until tadpo health --learner --wait 10 >/dev/null; do
  if ! kill -0 "$LEARNER_PID" 2>/dev/null; then
    echo "tadpo: the learner step ended before it was ready" >&2
    wait "$LEARNER_PID" || exit $?
    exit 1
  fi
done
echo "tadpo: learner of run $TADPO_RUN ready at $TADPO_ENDPOINT; starting the actors" >&2
srun --overlap --ntasks-per-node=1 bash -c node_actors &
ACTORS_PID=$!

# the trap interrupts `wait` (status 128 + 10): wait again for the learner's own status, which bash keeps for it
# even when the learner has exited meanwhile (asking `kill -0` instead races with that exit)
while true; do
  INTERRUPTED=0
  if wait "$LEARNER_PID"; then status=0; else status=$?; fi
  if [ "$INTERRUPTED" = 0 ]; then break; fi
done
scancel --signal=TERM "$SLURM_JOB_ID" || true  # the learner is gone: stop the actors
wait "$ACTORS_PID" || true
# the learner exits 0 only when its final checkpoint was written: requeue only then, or the run would restart older
if [ "$REQUEUE" = 1 ] && [ "$status" = 0 ]; then
  scontrol requeue "$SLURM_JOB_ID"
fi
exit "$status"
