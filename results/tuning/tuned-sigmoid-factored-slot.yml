SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper: best of 10 complete and 6 pruned trials (trial 15), mean validated rate 820.6 kbps on tuning seeds 100, 101, 102
    head: sigmoid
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
