# Third and last stage of the baseline recipe: the stage-2 agent (configs/baseline_finetune.yaml)
# fine-tuned at rho_max = 0.2 with a STOP that no longer pays to give up: a failed STOP costs
# 2 + 1 per metre of geodesic distance left, so quitting forfeits the progress reward still owed.
# Stage 2 learned to press STOP far from the goal in crowds (117 of 119 `id` failures); this
# stage trades that for persistence (docs/trainer.md).
# Run with --init-from <the stage-2 run>/model.pt.
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 1_200_000
  learning_rate: 2.5e-4
  anneal_lr: true
  update_epochs: 4
  num_minibatches: 2
  clip_coef: 0.2
  clip_vloss: false
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
env:
  failed_stop_penalty: 2.0
  failed_stop_penalty_per_m: 1.0
  sim: {}
  curriculum:
    - {name: final, steps: 1_200_000, rho_max: 0.2}
run:
  seed: 4
  torch_threads: 1
  run_dir: runs/baseline_persist
  checkpoint_every: 200_000
