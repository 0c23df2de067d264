#!/usr/bin/env bash
# seg3d run as a Slurm job array: task I of N does shard I of N of the sorted frames of every
# sequence in SEG3D_SEQUENCES (a folder of sequence folders, or a file listing them), written
# into SEG3D_OUT/<sequence>/<frame>/. Always --resume: a requeued, retried or resubmitted task
# skips the frames already done and redoes partial ones, so submitting the same array again
# finishes what a cancelled or failed task left.
#
# Submit (N tasks, at most 8 at a time), watch, resume, merge:
#   mkdir -p logs
#   sbatch --array=0-99%8 --export=ALL,SEG3D_SEQUENCES=/data/scans,SEG3D_OUT=/data/out,SEG3D_WEIGHTS=model.safetensors \
#       deploy/slurm/seg3d-array.sbatch
#   squeue --me -r                       # one line per task; tail -f logs/seg3d-<job>_<task>.out
#   sbatch --array=0-99%8 --export=ALL,... deploy/slurm/seg3d-array.sbatch   # resume: the same command
#   seg3d merge /data/out                # exit 0: all done; 6: resubmit; 2: some input is bad
#
# Environment: SEG3D_SEQUENCES, SEG3D_OUT, SEG3D_WEIGHTS (required); SEG3D_BIN (default: seg3d
# on PATH); SEG3D_ARGS (more `seg3d run` flags, e.g. "--score-thresh 0.5 --backend wgpu").
# The shard comes from SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_MIN/MAX and SLURM_ARRAY_TASK_COUNT;
# to redo some tasks only, submit those ids with SEG3D_ARGS="--shard-count N" (the id is then the
# shard index): sbatch --array=3,7 ...
#
# Exit codes (the task's state in sacct): 0 done; 2 bad input or flags (retrying will not help);
# 5 some frames failed (see the manifest); 1 or 4 other failures, worth a retry.
#
#SBATCH --job-name=seg3d
#SBATCH --array=0-3%4
#SBATCH --cpus-per-task=2
#SBATCH --output=logs/seg3d-%A_%a.out
#SBATCH --open-mode=append
#SBATCH --requeue
set -euo pipefail

: "${SEG3D_SEQUENCES:?set SEG3D_SEQUENCES to a folder of sequences or a list file (sbatch --export=ALL,SEG3D_SEQUENCES=...)}"
: "${SEG3D_OUT:?set SEG3D_OUT to the output folder shared by every task}"
: "${SEG3D_WEIGHTS:?set SEG3D_WEIGHTS to the model (a .safetensors file)}"
bin=${SEG3D_BIN:-seg3d}

echo "seg3d array task ${SLURM_ARRAY_TASK_ID:-?} of job ${SLURM_ARRAY_JOB_ID:-?} on $(hostname) at $(date -u +%FT%TZ)"
# Flex runs a thread per core the task may use (its CPU affinity, which Slurm's task/affinity
# or task/cgroup plugin sets from --cpus-per-task).
# shellcheck disable=SC2086 # SEG3D_ARGS is a list of flags
exec "$bin" run --sequences "$SEG3D_SEQUENCES" --weights "$SEG3D_WEIGHTS" --out "$SEG3D_OUT" --resume ${SEG3D_ARGS:-}
