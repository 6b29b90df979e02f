# Control for the memory agent: the shipped baseline trained further with exactly the
# memory agent's fine-tuning budget and PPO settings (configs/memory.yaml), but without memory.
# Comparing against this, not against the shipped checkpoint, keeps the extra training steps
# from passing for a memory effect. Run with --init-from checkpoints/baseline/model.pt.
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 400_000
  learning_rate: 1.0e-4
  anneal_lr: true
  update_epochs: 4
  num_minibatches: 2
  clip_coef: 0.2
  clip_vloss: false
  ent_coef: 0.005
  vf_coef: 0.5
  max_grad_norm: 0.5
env:
  failed_stop_penalty: 2.0
  failed_stop_penalty_per_m: 1.0   # as in the baseline's last stage (configs/baseline_persist.yaml)
  sim: {}
  curriculum:
    - {name: final, steps: 400_000, rho_max: 0.2}
run:
  seed: 1
  torch_threads: 1
  run_dir: runs/continue_baseline/seed1
  checkpoint_every: 200_000
