#!/bin/bash
# A tcmdp sweep on one Slurm allocation: Ray's head on the first node, a Ray worker on each of the others, then
# `tcmdp sweep SPEC --out OUT --address HEAD:PORT` from the first node. Submit it with the spec, a directory on a
# filesystem every node sees, and any more `tcmdp sweep` options:
#
#   sbatch --nodes=8 --cpus-per-task=32 slurm.sbatch paper /shared/runs/paper
#   sbatch --nodes=2 --cpus-per-task=16 --gpus-per-node=4 slurm.sbatch paper /shared/runs/paper \
#       --device cuda --gpus-per-run 0.25
#
# Every node needs the Python environment with tcmdp[sweep] installed: activate it before sbatch (Slurm passes
# the environment on), or name a script that activates it in TCMDP_ENV. A job stopped at its time limit leaves
# its trainings checkpointed; the same sbatch command again goes on from there and redoes nothing finished.
#SBATCH --job-name=tcmdp-sweep
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --exclusive

set -euo pipefail
usage="usage: sbatch slurm.sbatch SPEC OUT [tcmdp sweep options]"
spec=${1:?$usage}
out=${2:?$usage}
shift 2
if [ -n "${TCMDP_ENV:-}" ]; then
    # shellcheck disable=SC1090
    source "$TCMDP_ENV"
fi

mapfile -t nodes < <(scontrol show hostnames "$SLURM_JOB_NODELIST")
head=${nodes[0]}
port=${TCMDP_RAY_PORT:-6379}
head_ip=$(srun --nodes=1 --ntasks=1 -w "$head" hostname --ip-address | awk '{print $1}')
address="$head_ip:$port"
cpus=${SLURM_CPUS_PER_TASK:-$(nproc)}
gpus=${SLURM_GPUS_ON_NODE:-0}

srun --nodes=1 --ntasks=1 -w "$head" \
    ray start --head --node-ip-address="$head_ip" --port="$port" --num-cpus="$cpus" --num-gpus="$gpus" \
    --include-dashboard=false --disable-usage-stats --block &
for _ in $(seq 120); do
    ray health-check --address "$address" >/dev/null 2>&1 && break
    sleep 2
done
ray health-check --address "$address"

for node in "${nodes[@]:1}"; do
    srun --nodes=1 --ntasks=1 -w "$node" \
        ray start --address="$address" --num-cpus="$cpus" --num-gpus="$gpus" --disable-usage-stats --block &
done
# Every node in before the sweep starts, so that the sweep's probe checks that each one sees OUT.
for _ in $(seq 120); do
    alive=$(python -c "import ray; ray.init(address='$address', logging_level='ERROR'); \
print(sum(n['Alive'] for n in ray.nodes()))" 2>/dev/null || echo 0)
    [ "$alive" -ge "${#nodes[@]}" ] && break
    sleep 5
done

status=0
tcmdp sweep "$spec" --out "$out" --address "$address" "$@" || status=$?
ray stop --force >/dev/null 2>&1 || true
exit "$status"
