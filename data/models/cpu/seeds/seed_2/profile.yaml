name: cpu
seed: 2
total_steps: 15000
torch_threads: 1
device: cpu
checkpoint_freq: 5000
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
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
  target_entropy: auto
  optimize_memory_usage: false
eval:
  freq: 5000
  n_worlds: 30
  first_seed: 2000000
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
  - 9
  - 16
  depth_max: 20.0
  embed_dim: 144
  head: grid
  channels:
  - 32
  - 64
  - 64
  - 64
  kernels:
  - 5
  - 3
  - 3
  - 3
  strides:
  - 2
  - 2
  - 1
  - 1
  epochs: 20
  batch_size: 128
  learning_rate: 0.001
  augment: []
  near_weight: 0.0
  val_fraction: 0.1
  seed: 0
pipeline:
  environments:
    image_size:
    - 144
    - 256
    scenarios:
    - TL1
    - TL2
    - TL3
    - TL4
    - TU1
    - TU2
    - TU3
    - TU4
    - FP
    - PG
  train:
    retrain: false
    seed: 0
    training_seeds:
    - 0
    - 1
    - 2
  evaluate:
    methods:
    - apf
    - sac
    scenarios:
    - TL1
    - TL2
    - TL3
    - TL4
    - TU1
    - TU2
    - TU3
    - TU4
    - FP
    - PG
    speeds:
    - 2.0
    - 3.0
    - 3.5
    n_trials: 10
    workers: 2
    apf_image_size:
    - 144
    - 256
    training_seeds:
    - 0
    - 1
    - 2
    backend: process
  tables:
    n_boot: 10000
  figures:
    indoor: TL1
    outdoor: FP
    fig5_speed: 2.0
    fig5_seeds:
    - 0
    - 1
warm_start:
  demo_steps: 60000
  dagger_rounds: 5
  dagger_steps: 15000
  beta: 0.2
  speeds:
  - 2.0
  - 3.5
  noise_std:
  - 0.0
  - 0.6
  noise_rho: 0.8
  bc_epochs: 15
  bc_batch_size: 256
  bc_learning_rate: 0.001
  log_std: -2.0
  critic_warmup_steps: 5000
  bc_weight: 0.4
  workers: 2
  refit_epochs: 5
  refit_round_epochs: 2
  expert_temperature: 6.0
  expert_rollouts: switch
  expert_reach: null
  expert_clearance_gain: 12.0
  expert_path_gain: 0.1
  expert_path_room: 1.5
  expert_structure_clearance: true
