# smoke: the whole cpu pipeline (encoder pre-training, SAC on frozen features, held-out
# evaluation, checkpoints, export) at toy sizes; a few hundred steps, under a minute.
name: smoke
seed: 0
total_steps: 300
torch_threads: 1
device: cpu                     # torch device of the SAC networks: cpu | cuda | auto
checkpoint_freq: 200
memory_fraction: 0.5            # the replay buffer may take at most this share of free memory

env:
  id: mavca/Teleop-v0
  scenario: train
  v_d: 2.0                      # training speed (Sec. IV-A.1)
  image_size: [36, 64]
  eval_noise: true              # start offset and jerk noise of Sec. IV-C also in training [R]
  n_envs: 1
  vec_env: dummy
  kwargs: {}

policy:
  extractor: pretrained         # resnet34 | compact | pretrained
  extractor_kwargs: {}
  net_arch: [256, 128, 64]      # actor and critic MLPs (Fig. 2)
  encoder_driver: critic        # irrelevant for a frozen encoder

sac:
  learning_rate: 3.0e-4
  buffer_size: 1000
  batch_size: 32
  learning_starts: 100
  train_freq: 1
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
  target_entropy: auto

eval:
  freq: 300
  n_worlds: 1                   # held-out training-like corridors (not TL1-TL4)
  first_seed: 1000000
  eval_noise: true

pretrain:
  n_frames: 300
  max_episode_steps: 100
  noise_std: [0.2, 1.0]         # AR(1) jerk perturbation std range (action units)
  noise_rho: 0.9
  apf_fraction: 0.7             # episodes flown by APF-CATF (else tracking only)
  grid: [4, 8]                  # coarse depth target: rows x cols of per-cell min depth
  depth_max: 20.0               # [m] proximity target 1 - min(d, depth_max) / depth_max
  embed_dim: 32                 # = rows * cols: SAC sees the predicted grid (as cpu)
  head: grid
  channels: [32, 64, 64]
  kernels: [5, 3, 3]
  strides: [2, 2, 2]
  epochs: 1
  batch_size: 64
  learning_rate: 1.0e-3
  val_fraction: 0.2
  seed: 0
  randomize: null               # domain randomization of the frames (mavca.randomization): off

# Notebook parameters of ./reproduce.sh --profile smoke (mavca.pipeline): the whole pipeline in
# minutes, to prove it runs; its numbers mean nothing.
pipeline:
  environments: {image_size: [36, 64], scenarios: [TL1, PG]}
  train: {retrain: true, seed: 0, training_seeds: [0, 1]}
  evaluate: {methods: [apf, sac, apf_est], scenarios: [PG], speeds: [3.5], n_trials: 2, workers: 2,
             apf_image_size: [36, 64], training_seeds: [0, 1], backend: process}
  tables: {n_boot: 200}
  figures: {indoor: TL1, outdoor: PG, fig5_speed: 3.5, fig5_seeds: [0, 1]}
