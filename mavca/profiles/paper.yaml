# paper: Sec. IV-A.3 as stated - ResNet-34 (ImageNet weights when the file below exists; never
# downloaded), 144 x 256 frames, one CNN shared by actor and critic, MLPs 256-128-64, Adam,
# batch 256, 10^6 steps at v_d = 2 m/s. Needs a GPU (the paper: 32 h on a TITAN Xp).
# Values the paper does not state are SB3's SAC defaults, except the replay buffer (see below).
name: paper
seed: 0
total_steps: 1000000
torch_threads: 4
device: auto                    # torch device of the SAC networks: cpu | cuda | auto
checkpoint_freq: 50000
memory_fraction: 0.9            # the replay buffer may take at most this share of free memory

env:
  id: mavca/Teleop-v0
  scenario: train
  v_d: 2.0                      # Sec. IV-A.1
  image_size: [144, 256]        # Sec. IV-A
  eval_noise: true              # start offset and jerk noise of Sec. IV-C also in training [R]
  n_envs: 1
  vec_env: dummy
  kwargs: {}

policy:
  extractor: resnet34
  extractor_kwargs:
    weights_path: cache/resnet34-b627a593.pth   # torchvision's ImageNet file, if present
    freeze_bn: null             # null: keep ImageNet BN statistics when the weights are loaded
  net_arch: [256, 128, 64]      # Fig. 2 / Sec. III-D
  encoder_driver: critic        # the shared CNN is trained by the critic's TD loss (docs/experiments.md)

sac:
  learning_rate: 3.0e-4         # SB3 default; Adam (Sec. IV-A.3)
  buffer_size: 400000           # [R] 10^6 frames of 144x256x3 stored twice = 221 GB; 400k = 89 GB
  batch_size: 256               # Sec. IV-A.3
  learning_starts: 100          # SB3 default
  train_freq: 1                 # SB3 default: one update per env step
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
  target_entropy: auto

eval:
  freq: 50000
  n_worlds: 10                  # held-out training-like corridors (not TL1-TL4)
  first_seed: 1000000
  eval_noise: true

pretrain: null

# Notebook parameters of ./reproduce.sh --profile paper (mavca.pipeline): Table I in full.
pipeline:
  environments: {image_size: [144, 256], scenarios: [TL1, TL2, TL3, TL4, TU1, TU2, TU3, TU4, FP, PG]}
  train: {retrain: true, seed: 0, training_seeds: [0, 1, 2]}
  evaluate: {methods: [apf, sac], scenarios: [TL1, TL2, TL3, TL4, TU1, TU2, TU3, TU4, FP, PG,
                                             HB1, HB2, HB3, HB4],
             speeds: [2.0, 3.0, 3.5], n_trials: 10, workers: 2, apf_image_size: [144, 256],
             training_seeds: [0, 1, 2], backend: process}
  tables: {n_boot: 10000}
  figures: {indoor: TL1, outdoor: FP, fig5_speed: 2.0, fig5_seeds: [0]}
