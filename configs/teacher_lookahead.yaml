# Session 9, issue 4: checkpoints/teacher/stage1 fine-tuned with a people-aware teacher, the
# simulator's LookaheadAvoider (simulator/baselines.py): the field follower, except where its
# command would bring the robot within 0.1 m of a person within 2 s; there it slows down, waits
# or swerves, whichever makes the most progress without a predicted contact. It reads the crowd's true
# future (people ignore the robot), so only the training signal is privileged; the agent still
# sees its usual observations, including each person's last four positions. As in stage1, the
# weight falls from 1 to 0 (over 560k steps) and the last 240k steps are plain PPO: with the
# cross-entropy on, the sampled policy mixes the teacher's choices and succeeds less (train
# success ~0.6 in both recipes) until PPO sharpens it again.
# Run with --init-from checkpoints/teacher/stage1/model.pt. Results (it did not pass the
# avoidance on): checkpoints/README.md, teacher/, session 9.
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
  sim: {}
  curriculum:
    - {name: final, steps: 800_000, rho_max: 0.2}
teacher:
  kind: lookahead
  coef: 1.0
  anneal_steps: 560_000
run:
  seed: 41
  torch_threads: 1
  run_dir: runs/teacher_lookahead
  checkpoint_every: 200_000
