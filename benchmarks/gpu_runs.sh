#!/usr/bin/env bash
# Every GPU measurement recorded in benchmarks/RESULTS.md, by stage:
#   bash benchmarks/gpu_runs.sh OUT_DIR STAGE...
# Stages: census goals goals_fast concurrency ppo_profile loops branch_free hold_branch determinism_modes
#   determinism_paths throughput breakdown anchors determinism time_to_solve replay fuse
#   rover_speed rover_grid pendulum bitflip her search
# (GOALS / GOALS_FAST: which goals; ROVER_EPISODES: see rover_grid; HER_DEADLINE: see her; BREAKDOWN_TASKS / BREAKDOWN_AGENTS narrow the breakdown; STAGE_TIMEOUT (s) caps each stage)
# reproduce (REPRODUCE_STAGES: which stages of `python -m sles_jax.reproduce --scale thesis`, default all but the rover);
# reproduce_report (the same into runs/reproduce_thesis, a comma-joined group of stages at a time before REPORT_DEADLINE, the
# report and the stages' run directories copied out after each group).
# Each writes OUT_DIR/<stage>.log and, for grids, OUT_DIR/<stage>.tar.gz with the run directories (without per-agent
# parameters, finished-graph partials or checkpoints).
set -uo pipefail
out=$1; shift
mkdir -p "$out"
export PYTHONUNBUFFERED=1
# the command lines' compile cache in the working tree's git-ignored runs/, which a warm machine keeps between
# calls, so a stage a call cut after its compiling finds its programs on the next (the rover's MJX graphs
# compile for over 8 min on an H200)
export SLES_COMPILE_CACHE=${SLES_COMPILE_CACHE:-$PWD/runs/xla-cache}
runs=$(mktemp -d)
goal() {  # one of issue 44's GPU goals, by name
  case $1 in
    ppo) python3 benchmarks/anchors.py --algorithm ppo --agents 1 64 1024 --no-sb3 ;;
    ddpg|ddqn) python3 benchmarks/throughput.py --task "$1" --agents 4096 ;;
    td3) python3 benchmarks/anchors.py --algorithm td3 --agents 1 --no-sb3 ;;
    td3_64) python3 benchmarks/anchors.py --algorithm td3 --agents 1 --num-envs 64 --rejax-buffer 64000 --no-sb3 ;;
    *) echo "invalid goal $1: allowed are ppo, ddpg, ddqn, td3, td3_64" ;;
  esac 2>&1 | grep --line-buffered -vi warn  # line by line: a stage cut by its timeout keeps what it printed
}
for stage in "$@"; do
  log="$out/$stage.log"
  echo "== $stage $(date -u +%FT%TZ) (compile cache $SLES_COMPILE_CACHE: $(ls "$SLES_COMPILE_CACHE" 2>/dev/null \
    | wc -l) entries before)" | tee "$log"  # a warm cache shortens the compile_s and stage minutes it reports
  case $stage in
    census)  # issue 44: the per-step loop body of every family's compiled chunk on the GPU, beside the CPU's in RESULTS,
      # with its fusions by part of the step, and the same for the thesis-scale stages' graphs (bound by their launches)
      python3 benchmarks/hlo_census.py --agents 1 64 1024 --by-scope 2>&1 | grep -vi warn | tee -a "$log"
      for s in pendulum_shaped bitflip_shaped; do
        python3 benchmarks/hlo_census.py --stage $s --by-scope 2>&1 | grep -vi warn | tee -a "$log"
      done ;;
    goals)  # issue 44's GPU goals in priority order: PPO against rejax at 1 / 64 / 1 024 agents, DDPG at 4 096 agents
      # (default mode), TD3 against rejax at one agent and at one agent x 64 environments with both memories 64 000
      # (GOALS: which of them, default ppo ddpg td3 td3_64; ddqn: DDQN at 4 096 agents)
      for g in ${GOALS:-ppo ddpg td3 td3_64}; do goal "$g" | tee -a "$log"; done ;;
    goals_fast)  # PPO and TD3 against rejax with both sides in XLA's fast mode (rejax's default: `goals` gives
      # ours deterministic ops and rejax none), i.e. like for like, and what determinism costs each
      # (GOALS_FAST: which, default ppo td3 td3_64)
      for g in ${GOALS_FAST:-ppo td3 td3_64}; do XLA_FLAGS=--xla_gpu_deterministic_ops=false goal "$g" | tee -a "$log"; done ;;
    concurrency)  # issue 44: whether latency-bound graphs (the thesis-scale pendulum's 160 agents, ~1 ms a step) gain
      # from running in processes side by side on the one GPU
      for t in ddpg ddqn; do python3 -m benchmarks.concurrency --task $t --agents 160 --processes 1 2 4 2>&1 \
        | grep --line-buffered -vi warn | tee -a "$log"; done ;;
    ppo_profile)  # issue 44: where PPO's remaining gap to rejax is: kernels and kernel time per env step, both sides
      python3 benchmarks/anchors.py --algorithm ppo --agents 1 64 --no-sb3 --profile 2>&1 | grep -vi warn | tee -a "$log" ;;
    loops)  # issue 44: the family loops against the engine of 87f9829 (BASE, a checkout of it: git archive 87f9829),
      # side by side on this GPU
      python3 -m benchmarks.versus "${BASE:-.base}" --task ppo ddpg td3 --agents 1 1024 --rounds 1 2>&1 | tee -a "$log"
      python3 -m benchmarks.versus "${BASE:-.base}" --task ddpg --agents 4096 --rounds 1 2>&1 | tee -a "$log" ;;
    branch_free)  # issue 44: the off-policy program without a branch per step after the warm-up (the GPU's default)
      # against the CPU's program (a branch per step), side by side on this GPU
      for loop in branch-per-step branch-free; do
        python3 benchmarks/throughput.py --task ddqn ddpg td3 --agents 1 64 1024 --loop $loop 2>&1 | tee -a "$log"
      done ;;
    hold_branch)  # issue 44: the off-policy NaN hold inside the learning branch (branch hold-in-branch, carried as
      # HOLD_BRANCH: git archive hold-in-branch | tar -x -C .hold) against main on this GPU (this / other < 1: the
      # branch is faster); on the 2-core CPU it ran DDPG at one agent 0.81x
      python3 -m benchmarks.versus "${HOLD_BRANCH:-.hold}" --task ddqn ddpg td3 sac --agents 1 64 4096 --rounds 2 2>&1 \
        | tee -a "$log" ;;
    determinism_modes)  # issue 44 item 3: the price of each way of compiling (benchmarks/determinism.py's MODES):
      # DDPG and DDQN at 4 096 agents under each, then the same command repeated under each (compile cache off)
      timeout "${STAGE_TIMEOUT:-86400}" python3 -m benchmarks.determinism --throughput ddpg ddqn --agents 4096 \
        --modes deterministic fast deterministic-tuned 2>&1 | tee -a "$log" ;;
    determinism_paths)  # issue 44 item 3, the ways not yet measured: are the autotuned kernels, persisted once
      # (autotune-once), reproducible since PPROP's writes agree, and is a Triton gemm under deterministic ops
      # (deterministic-triton) as fast as the fast mode's? Their cost first, beside the two known modes, then PPROP's
      # two runs under each, the unmeasured modes first (the stage's timeout cuts the rest)
      timeout "${STAGE_TIMEOUT:-86400}" python3 -m benchmarks.determinism --throughput ddpg ddqn --agents 4096 \
        --modes autotune-once deterministic-triton fast deterministic --replays pprop 2>&1 | tee -a "$log" ;;
    throughput) python3 benchmarks/throughput.py --task ddpg ddqn td3 --agents 1 64 1024 4096 2>&1 | tee -a "$log" ;;
    breakdown) timeout "${STAGE_TIMEOUT:-86400}" python3 -m benchmarks.breakdown --task ${BREAKDOWN_TASKS:-ddqn ddpg td3} \
                 --agents ${BREAKDOWN_AGENTS:-1 64 1024 4096} 2>&1 | tee -a "$log" ;;
    anchors)  # TD3 like for like with rejax, with the profile of both programs (ops = kernels per step)
      timeout "${STAGE_TIMEOUT:-86400}" python3 benchmarks/anchors.py --agents 1 64 1024 --steps 1000 --no-sb3 \
        --profile 2>&1 | grep -vi warn | tee -a "$log" ;;
    determinism)  # issue 31: the same command twice, PPROP and EXPR, deterministic (default) and fast
      timeout "${STAGE_TIMEOUT:-86400}" python3 -m benchmarks.determinism 2>&1 | tee -a "$log" ;;
    time_to_solve)  # issue 25 on a GPU: time to -200 in Pendulum-v1 against the actors per agent
      for a in td3 sac ddpg; do timeout "${STAGE_TIMEOUT:-86400}" python3 -m benchmarks.time_to_solve --algorithm "$a" \
        --actors 1 16 64 256 1024 4096 2>&1 | tee -a "$log"; done ;;
    replay) python3 benchmarks/replay_cost.py --agents 1024 2>&1 | tee -a "$log" ;;
    fuse) python3 benchmarks/fuse_cost.py --grid pendulum_shaped 2>&1 | grep -v "^memory\|^compiling\|^graph " \
          | tee -a "$log" ;;  # the full grid (160 agents, 2 graphs) fused and apart, side by side
    pendulum|bitflip)
      for grid in "${stage}_shaped" "${stage}_nonshaped"; do
        python3 -m sles_jax.sweep --grid "$grid" --out "$runs/$grid" --no-progress 2>&1 | tee -a "$log"
      done ;;
    reproduce)  # the thesis's protocol for its claims, stage by stage (each prints its projected time first)
      python3 -m sles_jax.reproduce --scale thesis --out "$runs/reproduce_thesis" --no-progress \
        --stages ${REPRODUCE_STAGES:-ou_params timing bitflip_shaped pendulum_shaped pendulum_nonshaped bitflip_nonshaped} \
        2>&1 | tee -a "$log" ;;
    reproduce_report)  # issue 30: --scale thesis stage by stage into runs/ (kept while the machine stays warm),
      # a comma-joined group of stages at a time, each under what is left before REPORT_DEADLINE (epoch s); after
      # each group, the report of every finished stage
      for s in ${REPRODUCE_STAGES:-ou_params,bitflip_shaped,pendulum_shaped pendulum_nonshaped,bitflip_nonshaped}; do
        left=$(( ${REPORT_DEADLINE:-$(( $(date +%s) + 86400 ))} - $(date +%s) ))
        [ "$left" -gt 30 ] || { echo "no time left for $s" | tee -a "$log"; break; }
        timeout "$left" python3 -m sles_jax.reproduce --scale thesis --out runs/reproduce_thesis --no-progress \
          --stages ${s//,/ } 2>&1 | grep -v "^memory\|^compiling\|^graph \|^checkpoints" | tee -a "$log"
        if [ -f runs/reproduce_thesis/REPORT.md ]; then
          cp runs/reproduce_thesis/REPORT.md runs/reproduce_thesis/claims.csv runs/reproduce_thesis/stages.json "$out/"
          tar -czf "$out/figures.tar.gz" -C runs/reproduce_thesis figures
        fi
        # every finished stage's run directory (for `reproduce --from` here), in parts under the 16 MiB a file
        # that comes back (join: cat reproduce_runs.tar.gz.* | tar -xz)
        rm -f "$out"/reproduce_runs.tar.gz.*
        [ -d runs/reproduce_thesis/runs ] && tar -cz -C runs/reproduce_thesis --exclude=params --exclude=partial \
          --exclude=checkpoints runs | split -b 15M - "$out/reproduce_runs.tar.gz."
      done ;;
    search)  # issue 17's evidence at a budget the 2-core CPU could not afford: 64 agents, the pendulum for 100 episodes
      python3 -m benchmarks.search_evidence --agents 64 --budget pendulum=20000 --out "$runs/search" 2>&1 \
      | grep -v "^memory\|its configuration\|^  python" | tee -a "$log" ;;
    rover_speed)
      python3 benchmarks/rover_throughput.py --backend mjx --rovers 1024 8192 2>&1 | tee -a "$log"
      python3 benchmarks/rover_throughput.py --backend kinematic --rovers 8192 65536 2>&1 | tee -a "$log" ;;
    rover_grid)  # the full grid's wall time, projected from its first ROVER_EPISODES (default 200) of 1500 episodes
      # (config.json: train_s; progress.csv: elapsed_s by episode)
      e=${ROVER_EPISODES:-200}  # its tests every 50 episodes, or at the end of a shorter run
      python3 -m sles_jax.sweep --grid rover --set episodes=$e --set eval_every=$(( e < 50 ? e : 50 )) \
        --checkpoint-every 1e9 --out "$runs/rover" \
        --no-progress 2>&1 | tee -a "$log" ;;
    her)  # 60 000 episodes, or as many as fit before HER_DEADLINE (epoch seconds), timed on a 200-episode run
      episodes=60000; her=(benchmarks/learning_her.py --search --n 50 --set capacity=1000000)  # the paper's buffer
      if [ -n "${HER_DEADLINE:-}" ]; then
        python3 "${her[@]}" --episodes 200 --out "$runs/her_cal" > "$out/her_cal.log" 2>&1
        episodes=$(python3 -c "import csv; r = next(csv.DictReader(open('$runs/her_cal/summary.csv')))
per = float(r['wall_time_s']) / 200; left = $HER_DEADLINE - $(date +%s) - 2 * float(r['compile_s']) - 60
print(max(200, min(60000, int(left / per) // 100 * 100)))")
        echo "timed: $episodes episodes fit before the deadline" | tee -a "$log"
      fi
      python3 "${her[@]}" --episodes "$episodes" --out "$runs/her" 2>&1 \
      | grep -v "chunk/s" | tee -a "$log" ;;
  esac
  if ls "$runs"/* >/dev/null 2>&1; then
    tar -czf "$out/$stage.tar.gz" -C "$runs" --exclude=params --exclude=partial --exclude=checkpoints . \
      && rm -rf "${runs:?}"/*
  fi
done
