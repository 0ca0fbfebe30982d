name: cpu
seed: 0
total_steps: 100000
torch_threads: 1
checkpoint_freq: 10000
memory_fraction: 0.5
env:
  id: mavca/Teleop-v0
  scenario: train
  v_d: 2.0
  image_size:
  - 36
  - 64
  eval_noise: true
  n_envs: 2
  vec_env: subproc
  kwargs: {}
policy:
  extractor: pretrained
  extractor_kwargs: {}
  net_arch:
  - 256
  - 128
  - 64
  encoder_driver: critic
sac:
  learning_rate: 0.0003
  buffer_size: 300000
  batch_size: 256
  learning_starts: 5000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
  target_entropy: auto
  optimize_memory_usage: false
eval:
  freq: 10000
  n_worlds: 10
  first_seed: 1000000
  eval_noise: true
pretrain:
  n_frames: 30000
  max_episode_steps: 300
  noise_std:
  - 0.2
  - 1.0
  noise_rho: 0.9
  apf_fraction: 0.7
  grid:
  - 4
  - 8
  depth_max: 20.0
  embed_dim: 64
  channels:
  - 32
  - 64
  - 64
  kernels:
  - 5
  - 3
  - 3
  strides:
  - 2
  - 2
  - 2
  epochs: 15
  batch_size: 128
  learning_rate: 0.001
  val_fraction: 0.1
  seed: 0
