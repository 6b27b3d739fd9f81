#!/usr/bin/env bash
# A tadpo fleet as one Slurm job: the learner on the first node, actors as job steps on all nodes.
#   sbatch --nodes=3 deploy/cluster/fleet.sbatch            # STUDENTS/TEACHERS per node via --export
#SBATCH --job-name=tadpo
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=8
#SBATCH --time=12:00:00
set -euo pipefail
RUN=${RUN:-slurm-$SLURM_JOB_ID}
STUDENTS=${STUDENTS:-4}   # student actors per node
TEACHERS=${TEACHERS:-2}   # teacher actors per node
ENV_ID=${ENV_ID:-tadpo/OffRoad-hybrid-student-v0}
LEARNER_HOST=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
ENDPOINT=tcp/$LEARNER_HOST:7447

srun --nodes=1 --ntasks=1 -w "$LEARNER_HOST" tadpo learner --run "$RUN" --env "$ENV_ID" --algo tadpo --p 0.5 \
  --listen tcp/0.0.0.0:7447 --checkpoint-dir "runs/$RUN" &
sleep 20
# one step per node; each starts its actors (ids carry the node name, so they are unique in the run)
srun --ntasks-per-node=1 bash -c '
  for i in $(seq 0 $(('"$STUDENTS"' - 1))); do
    tadpo actor --role student --id "student-$(hostname -s)-$i" --run '"$RUN"' --env '"$ENV_ID"' \
      --connect '"$ENDPOINT"' --listen tcp/0.0.0.0:0 --seed $((RANDOM)) &
  done
  for i in $(seq 0 $(('"$TEACHERS"' - 1))); do
    tadpo actor --role teacher --teacher mppi --id "teacher-$(hostname -s)-$i" --run '"$RUN"' \
      --env '"${ENV_ID/-student/-teacher}"' --connect '"$ENDPOINT"' --listen tcp/0.0.0.0:0 --seed $((RANDOM)) &
  done
  wait' &
wait
