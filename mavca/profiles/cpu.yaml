# cpu: learns on two CPU cores in at most two hours (this reproduction's budget). Pixel SAC on CPU is bound
# by the CNN's gradient steps, so the encoder is trained once by supervision (coarse depth from
# the RGB frame) and frozen; SAC then trains only the 256-128-64 heads on its features. SAC from
# scratch on 2 cores learns to hold a free lane, not to look, so the actor is warm-started from a
# privileged expert (warm_start: demonstrations, DAgger; mavca.imitation) and SAC fine-tunes it.
name: cpu
seed: 0
total_steps: 15000              # SAC fine-tuning after the warm start; best held-out checkpoint shipped
torch_threads: 1
device: cpu                     # torch device of the SAC networks: cpu | cuda | auto
checkpoint_freq: 5000
memory_fraction: 0.5            # the replay buffer may take at most this share of free memory

env:
  id: mavca/Teleop-v0
  scenario: train
  v_d: 2.0                      # training speed (Sec. IV-A.1)
  image_size: [36, 64]          # 1/4 of the paper's 144 x 256, same aspect and FoV
  eval_noise: true              # start offset and jerk noise of Sec. IV-C also in training [R]
  n_envs: 2
  vec_env: subproc
  kwargs: {}

policy:
  extractor: pretrained         # resnet34 | compact | pretrained
  extractor_kwargs: {}
  net_arch: [256, 128, 64]      # actor and critic MLPs (Fig. 2)
  encoder_driver: critic        # irrelevant for a frozen encoder

sac:
  learning_rate: 3.0e-4
  buffer_size: 300000           # features are 76 float32: 0.2 GB
  batch_size: 256               # as the paper
  learning_starts: 1000          # the buffer already holds the warm start's transitions
  train_freq: 1
  gradient_steps: 1
  gamma: 0.99
  tau: 0.005
  ent_coef: auto
  target_entropy: auto

eval:
  freq: 5000                    # SAC's held-out SR oscillates: evaluate often, keep the best
  n_worlds: 30                  # held-out training-like corridors (not TL1-TL4); 10 picked badly
  first_seed: 2000000           # apart from benchmarks/held_out_check.py's 10^6 + 10 ... + 69
  eval_noise: true

pretrain:
  n_frames: 30000
  max_episode_steps: 300
  noise_std: [0.2, 1.0]         # AR(1) jerk perturbation std range (action units)
  noise_rho: 0.9
  apf_fraction: 0.7             # episodes flown by APF-CATF (else tracking only)
  grid: [9, 16]                 # coarse depth target: rows x cols of per-cell min depth
  depth_max: 20.0               # [m] proximity target 1 - min(d, depth_max) / depth_max
  embed_dim: 144                # = rows * cols: SAC sees the predicted grid itself
  head: grid                    # padded convs to a 9 x 16 map, local + global read-out
  channels: [32, 64, 64, 64]
  kernels: [5, 3, 3, 3]
  strides: [2, 2, 1, 1]
  epochs: 20
  batch_size: 128
  learning_rate: 1.0e-3
  val_fraction: 0.1
  seed: 0
  randomize: null               # domain randomization of the frames (mavca.randomization): off

warm_start:                     # mavca.imitation (the expert is never deployed)
  demo_steps: 60000             # perturbed expert flights: encoder frames and the first fit
  dagger_rounds: 5
  dagger_steps: 15000           # per round, flown by the actor (or the expert, p = beta)
  beta: 0.2
  speeds: [2.0, 3.5]            # v_d ~ U(2, 3.5) per episode: the evaluation's range [R]
  noise_std: [0.0, 0.6]         # AR(1) perturbation std range of the demonstrations
  noise_rho: 0.8
  bc_epochs: 15
  bc_batch_size: 256
  bc_learning_rate: 1.0e-3
  log_std: -2.0                 # SAC starts from a narrow policy around the fitted mean
  critic_warmup_steps: 5000     # critic-only updates on the warm-start transitions
  bc_weight: 0.4                # TD3+BC's alpha = 2.5: L = (a log pi - Q) / mean|Q| + 0.4 BC
  workers: 2
  refit_epochs: 5               # encoder epochs on demonstrations + DAgger frames after DAgger (0: none)
  refit_round_epochs: 2         # the same between DAgger rounds, before the next is flown (0: none)
  expert_temperature: 6.0       # softmin of the expert's candidates: smoother labels than 2
  expert_clearance_gain: 12.0   # weight of the plan's clearance penalty (more: more room kept)
  expert_path_gain: 0.1         # [1/m^2] weight of the distance to the plan's path
  expert_path_room: 1.5         # [m] the path term counts only where the room is at least this (0: everywhere)
  expert_structure_clearance: true  # floor, walls, ceiling count in the clearance penalty

# Notebook parameters of ./reproduce.sh --profile cpu (mavca.pipeline): Table I in full.
pipeline:
  environments: {image_size: [144, 256], scenarios: [TL1, TL2, TL3, TL4, TU1, TU2, TU3, TU4, FP, PG]}
  train: {retrain: false, seed: 0, training_seeds: [0, 1, 2]}
  evaluate: {methods: [apf, sac, apf_est],
             scenarios: [TL1, TL2, TL3, TL4, TU1, TU2, TU3, TU4, FP, PG, HB1, HB2, HB3, HB4],
             speeds: [2.0, 3.0, 3.5], n_trials: 10, workers: 2, apf_image_size: [144, 256],
             training_seeds: [0, 1, 2], backend: process}
  tables: {n_boot: 10000}
  figures: {indoor: TL1, outdoor: FP, fig5_speed: 2.0, fig5_seeds: [0, 1]}
