#!/bin/bash
# flapai: flapai experiment sweep --preset ffnn --seeds 5 --first-seed 20 --variant 'net-lr-0.0005=--net-lr 0.0005'
# Array task K trains (or resumes) run K of the experiment in /work/main/runs/ffnn-sweep-lr and evaluates its chosen model.
# Resubmit by hand with `sbatch --array=0-9 /work/main/runs/ffnn-sweep-lr/slurm/array.sh` (a finished run's task ends at once),
# or run the command above again: it submits only the runs neither finished nor queued.
#SBATCH --job-name=flapai-ffnn-sweep-lr
#SBATCH --output=/work/main/runs/ffnn-sweep-lr/logs/slurm-%A_%a.log
#SBATCH --open-mode=append
#SBATCH --requeue
#SBATCH --signal=B:USR1@300
#SBATCH --cpus-per-task=1
export RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
exec '/work/main/runs/bin/flapai-sweep' experiment run '/work/main/runs/ffnn-sweep-lr' --task "$SLURM_ARRAY_TASK_ID"
