# Site memory: the memory agent fine-tuned on buildings with lasting hidden facts (blind doors,
# glass; docs/simulator.md "Site facts"), where a map's earlier episodes tell about its later ones.
# Run with
#   --init-from checkpoints/memory_signal/seed1/model.pt
# (the headline memory agent of the same seed). Its control is configs/site_control.yaml from that
# seed's control (checkpoints/continue_teacher/seedS): the same worlds and budget, no memory.
# Departures from configs/memory_signal.yaml:
#   env.sim.site.enabled   site facts in every training map, and the `site_pose` observation
#   env.sim.map_repeat: 6  each world plays 6 episodes on a map, then a fresh map
#   memory.site_radius: 2  entries carry the robot's map position, queries retrieve among the
#                          entries within 2 m (the service's near filter): the design the
#                          neighbour measurement picks (results/site_memory/neighbours.md)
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
memory:
  enabled: true
  capacity: 512
  top_k: 5
  tau: 1.0
  lookahead: 6
  top_p: 0.05
  query: obs
  signed_action: true
  orth_coef: 1.0
  column_gain: 1.0
  input_norm: true
  learning_rate: 3.0e-4
  site_radius: 2.0
run:
  seed: 1
  torch_threads: 1
  run_dir: runs/site_memory/seed1
  checkpoint_every: 50_000
