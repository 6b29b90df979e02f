# Second half of the baseline recipe: fine-tune the curriculum-trained agent at the final
# density (rho_max = 0.2, per-episode density ~ U[0, 0.2]: the `id` distribution), with a fresh
# learning-rate schedule. Run with --init-from <first run>/model.pt (docs/trainer.md).
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 1_600_000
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
  sim: {}
  curriculum:
    - {name: final, steps: 1_600_000, rho_max: 0.2}
run:
  seed: 2
  torch_threads: 1
  run_dir: runs/baseline_ft
  checkpoint_every: 200_000
