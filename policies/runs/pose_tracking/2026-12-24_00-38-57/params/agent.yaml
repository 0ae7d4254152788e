experiment_name: pose_tracking
num_steps_per_env: 24
max_iterations: 12600
save_interval: 25
seed: 42
init_at_random_ep_len: true
obs_groups:
  actor:
  - policy
  critic:
  - critic
algorithm:
  class_name: wbpose.ppo:SyncFreePPO
  value_loss_coef: 1.0
  use_clipped_value_loss: true
  clip_param: 0.2
  entropy_coef: 0.005
  num_learning_epochs: 5
  num_mini_batches: 4
  learning_rate: 0.001
  critic_learning_rate: null
  schedule: adaptive
  gamma: 0.99
  lam: 0.95
  desired_kl: 0.01
  max_grad_norm: 1.0
  cuda_graph: true
actor:
  class_name: MLPModel
  hidden_dims:
  - 512
  - 256
  - 128
  activation: elu
  obs_normalization: true
  init_std: 0.5
  min_std: null
critic:
  class_name: MLPModel
  hidden_dims:
  - 512
  - 256
  - 128
  activation: elu
  obs_normalization: true
  init_std: null
  min_std: null
logger: tensorboard
check_for_nan: true
schedule:
  start: 3000
  every: 1200
  action_std: 0.15
  entropy_coef: 0.0
