# The pretrain.randomize section that data/models/cpu/encoder_dr.pt was trained with
# (python -m mavca.randomization): domain randomization of the depth encoder's frames. Every key
# is a field of mavca.profiles.RandomizeArgs, where its meaning and unit are; a profile takes
# this mapping as its pretrain.randomize (null there: off, the frames the env draws).
plain_fraction: 0.1             # episodes drawn as the env draws them (no randomization)
open_field_fraction: 0.4        # episodes in an open field (scenes.open_field), else a corridor
distractors: [0, 24]            # extra random boxes, cylinders, spheres per world
distractor_size: [0.1, 1.2]     # [m] their half extents (radius)
texture_fraction: 0.8           # a material of the world drawn with a bank texture
texture_bank: 96                # randomized textures made per collection
procedural_fraction: 0.5        # of the bank: procedural patterns, else recoloured materials
hue_shift: 0.5                  # [turns] hue rotation of a recoloured material, U(-h, h)
texture_saturation: [0.2, 1.8]  # saturation scale of a recoloured material
texture_value: [0.4, 1.5]       # brightness scale of a recoloured material
light_elevation_deg: [10.0, 90.0]  # [deg] light above the horizon, any azimuth
light_ambient: [0.2, 0.7]       # the env's: 0.45
light_diffuse: [0.2, 0.8]       # the env's: 0.55
light_specular: [0.0, 0.1]      # the env's: 0.02
light_tint: 0.3                 # each channel of the light's colour 1 - U(0, 0.3)
background_fraction: 0.6        # beyond the far plane (sky, corridor end): a random colour
camera_position_std: 0.05       # [m] per axis, clipped at 2 std
camera_angle_std_deg: 2.0       # [deg] roll, pitch, yaw, clipped at 2 std
photometric_fraction: 0.8       # frames with the jitter below
brightness: 0.12                # additive, fraction of full scale, U(-b, b)
contrast: [0.6, 1.4]            # scale about the frame's mean
saturation: [0.3, 1.6]          # 0: grey
gamma: [0.7, 1.4]
channel_gain: 0.12              # per channel U(1 - g, 1 + g)
pixel_noise_std: [0.0, 8.0]     # [grey levels] Gaussian noise std
blur_fraction: 0.25             # of the jittered frames
blur_sigma_px: [0.3, 0.9]       # [px] Gaussian blur std
slender_fraction: 0.5           # of the distractors: long thin cylinders (poles, bars)
slender_radius: [0.03, 0.15]    # [m]
slender_half_length: [0.5, 3.0] # [m]
