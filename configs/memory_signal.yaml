# The memory agent with the departures from the paper's recipe that let the memory carry
# information on the memory probe (studies/memory_probe.py, results/memory_probe/
# memory_probe.json), on the strongest base: models/navigator
# (configs/baseline_teacher.yaml, 92.6% SR on `id`). Run with
#   --init-from models/navigator/model.pt
# Its control is configs/continue_baseline.yaml from the same checkpoint: same budget and PPO
# settings (those of configs/memory.yaml), no memory. Departures from configs/memory.yaml, each
# a memory.* option that --set can turn back off for an ablation row:
#   query: obs            retrieve by the observation embeddings enc(o_t) (Table IV's "all obs"):
#                         on the probe the hidden-state query's retrieval mixes maps
#   signed_action: true   scorecards also carry their action signed by their label, so m_hat
#                         says which retrieved action went well
#   orth_coef: 1.0        L_orth 100x stronger: it keeps the retrieval projections apart
#   column_gain: 1.0      the GRU's memory columns start at a fresh agent's init, not at zero
#                         (zero columns pass the heads no gradient)
#   input_norm: true      m_hat RMS-normalised at the GRU input, with a learned gain: without
#                         it m_hat's drive stays ~2% of the observations' on this task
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
  failed_stop_penalty_per_m: 1.0
  sim: {}
  curriculum:
    - {name: final, steps: 400_000, rho_max: 0.2}
memory:
  enabled: true              # paper defaults otherwise: N 512, K 5, tau 1, k 6, p 5%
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
  learning_rate: 3.0e-4      # the new heads start from scratch: 3x the fine-tuning rate
run:
  seed: 1
  torch_threads: 1
  run_dir: runs/memory_signal/seed1
  checkpoint_every: 200_000
