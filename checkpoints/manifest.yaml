# The shipped runs: every run folder under checkpoints/ and models/, with its role, the recipe
# that trained it (configs/*.yaml, plus --set overrides), the run it was fine-tuned from (base),
# the run it is compared against (control) and its seeds. Schema and loader:
# src/scorecard/trainer/manifest.py; tests/trainer/test_manifest.py checks it against the tree
# (every folder listed and present, every base and recipe found, each run's recorded init_from
# resolving to its base) and checkpoints/README.md against it (`scorecard models runs`).

# Folders renamed since their runs were trained: the path a run's config.yaml and model.pt
# record as init_from -> the run it is now (the same model.pt, byte for byte).
moved:
  checkpoints/teacher/stage1: models/navigator

# Bases that are not in the tree: how each was made, the folder its runs record, and where git
# history keeps it.
unshipped:
  - name: baseline stage 1
    recorded: runs/baseline
    what: the PPO-GRU baseline's first stage, from scratch
    recipe: configs/baseline.yaml
    seed: 1
    base: null
    history: c811a10:checkpoints/baseline_stage1
  - name: baseline stage 2
    recorded: checkpoints/baseline_stage2
    what: the baseline's second stage
    recipe: configs/baseline_finetune.yaml
    seed: 2
    base: baseline stage 1
    history: c811a10:checkpoints/baseline_stage2
  - name: route-hint stage 1
    recorded: runs/s12/route_ft_s81
    what: the navigator fine-tuned once with the privileged route hint
    recipe: configs/route_hint_finetune.yaml
    seed: 81
    base: models/navigator
    history: c811a10:checkpoints/route_hint/stage1

runs:
  # The release models (models/NAME/README.md is each one's card).
  - path: models/navigator
    role: release model
    what: the paper-faithful navigator, the default model and the base of the memory agents
    recipe: configs/baseline_teacher.yaml
    seeds: [21]
    base: null
    read_by: scorecard eval, scorecard table1; the base of memory_signal and continue_teacher
  - path: models/navigator-route-hint
    role: release model
    what: the navigator with the map's route (privileged observation)
    recipe: configs/route_hint_finetune.yaml
    overrides: [run.pipeline=false]
    seeds: [84]
    base: route-hint stage 1
    read_by: scorecard models
  - path: models/navigator-memory
    role: release model
    what: the memory agent of the headline tables (seed 1 of memory_signal)
    recipe: configs/memory_signal.yaml
    seeds: [1]
    base: models/navigator
    control: checkpoints/continue_teacher/seed{seed}
    weights: checkpoints/memory_signal/seed{seed}
    read_by: scorecard demo, scorecard fleet run and compare, scorecard curate-effect
  - path: models/memory-probe
    role: release model
    what: the memory probe's agent (variant probe_agent of studies/memory_probe.py)
    recipe: configs/memory_probe.yaml
    overrides: [memory.query=obs, memory.signed_action=true, memory.orth_coef=1.0]
    seeds: [1]
    base: null
    read_by: scorecard reproduce (the memory probe)
  - path: models/site-memory
    role: release model
    what: the site-memory agent (seed 1 of site_memory)
    recipe: configs/site_memory.yaml
    seeds: [1]
    base: checkpoints/memory_signal/seed{seed}
    control: checkpoints/site_control/seed{seed}
    weights: checkpoints/site_memory/seed{seed}
    read_by: scorecard demo --site

  # The headline tables: the memory agent on the navigator, and its control.
  - path: checkpoints/memory_signal/seed{seed}
    role: memory agent
    what: the memory agent of configs/memory_signal.yaml on the navigator
    recipe: configs/memory_signal.yaml
    seeds: [1, 2, 3]
    base: models/navigator
    control: checkpoints/continue_teacher/seed{seed}
    read_by: Tables II, III, V; scorecard demo, fleet run and compare, curate-effect (seed 1)
  - path: checkpoints/continue_teacher/seed{seed}
    role: control
    what: the control of memory_signal, the navigator trained as long without memory
    recipe: configs/continue_baseline.yaml
    seeds: [1, 2, 3]
    base: models/navigator
    read_by: Tables II, III (baseline column); the base of site_control
  - path: checkpoints/memory_signal_no_norm/seed{seed}
    role: ablation
    what: memory_signal without the RMS norm of m_hat
    recipe: configs/memory_signal.yaml
    overrides: [memory.input_norm=false]
    seeds: [1]
    base: models/navigator
    control: checkpoints/continue_teacher/seed{seed}
    read_by: the input_norm ablation rows (table2_no_norm, table3_no_norm)

  # The paper's recipe on the baseline.
  - path: checkpoints/baseline
    role: baseline
    what: the PPO-GRU baseline without memory, the last of three stages
    recipe: configs/baseline_persist.yaml
    seeds: [4]
    base: baseline stage 2
    read_by: Table I; the base of memory, continue_baseline and the ablations
  - path: checkpoints/memory/seed{seed}
    role: memory agent
    what: the memory agent of the paper's recipe on the baseline
    recipe: configs/memory.yaml
    seeds: [1, 2, 3]
    base: checkpoints/baseline
    control: checkpoints/continue_baseline/seed{seed}
    read_by: Tables II-V with the paper's recipe
  - path: checkpoints/continue_baseline/seed{seed}
    role: control
    what: the control of memory, the baseline trained as long without memory
    recipe: configs/continue_baseline.yaml
    seeds: [1, 2, 3]
    base: checkpoints/baseline
    read_by: Tables II, III with the paper's recipe (baseline column)
  - path: checkpoints/ablations/no_orth/seed{seed}
    role: ablation
    what: "Table IV: the hidden-state query without L_orth"
    recipe: configs/memory.yaml
    overrides: [memory.orth_coef=0]
    seeds: [1]
    base: checkpoints/baseline
    control: checkpoints/memory/seed{seed}
    read_by: Table IV
  - path: checkpoints/ablations/query_obs/seed{seed}
    role: ablation
    what: "Table IV: the query from all observations"
    recipe: configs/memory.yaml
    overrides: [memory.query=obs]
    seeds: [1]
    base: checkpoints/baseline
    control: checkpoints/memory/seed{seed}
    read_by: Table IV
  - path: checkpoints/ablations/query_human/seed{seed}
    role: ablation
    what: "Table IV: the query from the human features"
    recipe: configs/memory.yaml
    overrides: [memory.query=human]
    seeds: [1]
    base: checkpoints/baseline
    control: checkpoints/memory/seed{seed}
    read_by: Table IV
  - path: checkpoints/ablations/rekey/seed{seed}
    role: ablation
    what: "Table IV: re-keying the buffer with the current f_c"
    recipe: configs/memory.yaml
    overrides: [memory.rekey=true]
    seeds: [1]
    base: checkpoints/baseline
    control: checkpoints/memory/seed{seed}
    read_by: Table IV

  # Site memory (docs/site-memory.md).
  - path: checkpoints/site_memory/seed{seed}
    role: memory agent
    what: memory_signal fine-tuned on sites, retrieving within 2 m of the robot
    recipe: configs/site_memory.yaml
    seeds: [1, 2, 3]
    base: checkpoints/memory_signal/seed{seed}
    control: checkpoints/site_control/seed{seed}
    read_by: studies/site_memory.py; scorecard demo --site (seed 1)
  - path: checkpoints/site_control/seed{seed}
    role: control
    what: the control of site_memory, continue_teacher on the same worlds without memory
    recipe: configs/site_control.yaml
    seeds: [1, 2, 3]
    base: checkpoints/continue_teacher/seed{seed}
    read_by: studies/site_memory.py
