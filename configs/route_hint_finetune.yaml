# The navigator-route-hint release model (models/navigator-route-hint): models/navigator
# fine-tuned, twice in a row, with the simulator's privileged route hint (env.sim.route_hint: the
# bearing to the point of least geodesic distance on a 1 m ring and the geodesic distance, what a
# global planner on the map would hand a local policy). The navigator's extra contacts over the
# geodesic follower sit in the episodes where the crowd pushes it off its route and it never
# finds it again; the follower, which reads the map, never has to. With the hint both know the
# route, and what is left to compare is how they treat people.
# The grown GRU input starts at zero (load_pretrained), so the run starts out as the navigator.
# Run with --init-from models/navigator/model.pt, then again from that run's model.pt
# (models/navigator-route-hint/README.md). Rollouts are pipelined (run.pipeline): with the run
# alone on 2 cores, about 1.7x faster than inline.
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 800_000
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
    route_hint: 1.0
  curriculum:
    - {name: final, steps: 800_000, rho_max: 0.2}
run:
  seed: 81
  torch_threads: 1
  sim_threads: 1
  pipeline: true
  run_dir: runs/route_hint_ft
  checkpoint_every: 200_000
