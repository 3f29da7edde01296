# A pilot (2026-12-21): the linear head's options settings (options-linear-baseline.yml) with the env's
# observation="relative" (every active user's offset from the UAV appended to the state), tuning seed 101
SAGIN-Hotspot-v0:
  fedpg-ap:
    head: linear
    credit: factored-slot
    learning_rate: 0.00012876814977002426
    local_learning_rate: 0.007481386288874242
    gamma: 0.9
    iw_clip: 2.778011302014682
    adam_beta1: 0.5
    adam_beta2: 0.999
    adam_eps: 4.4644308422458653e-07
    head_gain: 0.1662846398099364
    phase_lr_scale: 423.65763020410554
    phase_logits: constant
    flight: cartesian
    observation: relative
