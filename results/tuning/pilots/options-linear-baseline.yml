# The first trial of the linear head's options study: sagin-fed tune --method fedpg-ap --head linear ... --baseline
# results/tuning/pilots/options-linear-baseline.yml. The sigmoid head's options study's best (trial 15 of
# fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, tuning seeds 100-102) with the linear head: its pilot
# on seed 101 (options-linear/) validated 812.6 kbps against 769.1 with the sigmoid head (docs/tuning.md)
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
