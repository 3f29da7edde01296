SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper: best of 10 complete and 6 pruned trials (trial 15), mean validated rate 820.6 kbps on tuning seeds 100, 101, 102
    head: sigmoid  # trial 15
    credit: factored-slot  # trial 15
    learning_rate: 0.00012876814977002426  # trial 15
    local_learning_rate: 0.007481386288874242  # trial 15
    gamma: 0.9  # trial 15
    iw_clip: 2.778011302014682  # trial 15
    adam_beta1: 0.5  # trial 15
    adam_beta2: 0.999  # trial 15
    adam_eps: 4.4644308422458653e-07  # trial 15
    head_gain: 0.1662846398099364  # trial 15
    phase_lr_scale: 423.65763020410554  # trial 15
    phase_logits: constant  # trial 15
    flight: cartesian  # trial 15
