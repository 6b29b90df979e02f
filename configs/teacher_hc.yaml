# Session 8, issue 4: the second stage of the teacher recipe. The first (configs/baseline_teacher.yaml)
# navigates well but touches people as often per decision as the scripted follower it learned
# from. Here contacts with people cost 0.2 per decision (walls keep 0.1), and the teacher stays on
# at a constant weight of 0.5, but only labels states with nobody within 1 m: it keeps the agent
# from getting lost (what contact costs did without it, session 6), while near people the reward
# alone decides. Run with --init-from the first stage's model.pt.
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 1_200_000
  learning_rate: 2.5e-4
  anneal_lr: true
  gamma: 0.99
  gae_lambda: 0.95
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
  sim:
    human_collision_cost: 0.2
  curriculum:
    - {name: final, steps: 1_200_000, rho_max: 0.2}
teacher:
  kind: field_follower
  coef: 0.5
  clear_radius: 1.0
run:
  seed: 25
  torch_threads: 1
  run_dir: runs/teacher_hc
  checkpoint_every: 200_000
