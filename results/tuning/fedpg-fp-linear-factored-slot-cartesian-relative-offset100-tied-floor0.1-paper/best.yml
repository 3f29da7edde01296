SAGIN-Hotspot-v0:
  fedpg-fp:  # sagin-fed tune study fedpg-fp-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper: best of 17 complete and 0 pruned trials (trial 14), mean validated rate 1084 kbps on tuning seeds 100, 101, 102
    head: linear  # trial 14
    credit: factored-slot  # trial 14
    learning_rate: 0.0005395802317448633  # trial 14
    gamma: 0.9  # trial 14
    adam_beta1: 0.5  # trial 14
    adam_beta2: 0.9999  # trial 14
    adam_eps: 4.483044703494145e-08  # trial 14
    head_gain: 0.4384083542872334  # trial 14
    phase_lr_scale: 483.16786727165555  # trial 14
    iw_clip: null  # trial 14
    phase_logits: tied  # trial 14
    lr_floor: 0.1  # trial 14
    flight: cartesian  # trial 14
    observation: relative  # trial 14
    offset_scale: 100.0  # trial 14
