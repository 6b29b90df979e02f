# A minute-long run on the real simulator: checks the whole pipeline, learns little.
agent:
  hidden_size: 64
ppo:
  num_envs: 8
  num_steps: 64
  total_steps: 8192
env:
  curriculum:
    - {name: nocrowd, steps: 4096, rho_max: 0.0}
    - {name: crowd, steps: 4096, rho_max: 0.05, rho_max_end: 0.2}
run:
  run_dir: runs/smoke
  checkpoint_every: 4096
