# The memory agent: the shipped baseline fine-tuned with the scorecard memory, the
# paper's "context = m_hat" (and, with the feature zeroed at evaluation, "context = 0").
# Same budget and PPO settings as configs/continue_baseline.yaml, its control.
# Run with --init-from checkpoints/baseline/model.pt: the GRU's new input columns start at
# zero, so training starts from exactly the baseline's behaviour.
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
memory:
  enabled: true              # paper defaults: N 512, K 5, tau 1, k 6, p 5%, L_orth on
  capacity: 512
  top_k: 5
  tau: 1.0
  lookahead: 6
  top_p: 0.05
  query: hidden
  orth_coef: 0.01
  learning_rate: 3.0e-4      # the new heads start from scratch: 3x the fine-tuning rate
run:
  seed: 1
  torch_threads: 1
  run_dir: runs/memory/seed1
  checkpoint_every: 200_000
