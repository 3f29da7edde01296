SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper: best of 13 complete and 3 pruned trials (trial 6), mean validated rate 960.6 kbps on tuning seeds 100, 101, 102
    head: linear
    credit: factored-slot
    learning_rate: 0.0007338528297475621
    gamma: 0.9
    adam_beta1: 0.5
    adam_beta2: 0.9999
    adam_eps: 1.8680357711025665e-08
    head_gain: 0.6111447969124154
    phase_lr_scale: 247.63985677353782
    iw_clip: null
    phase_logits: constant
    flight: cartesian
    observation: relative
