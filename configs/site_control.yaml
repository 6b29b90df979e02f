# Control for site memory (configs/site_memory.yaml): the same worlds (site facts on, 6 episodes
# per map), budget and PPO settings, without memory. Run with
#   --init-from checkpoints/continue_teacher/seed1/model.pt
# (the control of the headline memory agent of the same seed).
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 150_000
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
  failed_stop_penalty_per_m: 1.0
  sim:
    map_repeat: 6
    site: {enabled: true}
  curriculum:
    - {name: final, steps: 150_000, rho_max: 0.2}
run:
  seed: 1
  torch_threads: 1
  run_dir: runs/site_control/seed1
  checkpoint_every: 50_000
