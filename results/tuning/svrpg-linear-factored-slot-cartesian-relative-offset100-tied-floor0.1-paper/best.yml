SAGIN-Hotspot-v0:
  svrpg:  # sagin-fed tune study svrpg-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper: best of 16 complete and 0 pruned trials (trial 0), mean validated rate 1032 kbps on tuning seeds 100, 101, 102
    head: linear  # trial 0
    credit: factored-slot  # trial 0
    learning_rate: 0.0007338528297475621  # trial 0
    gamma: 0.9  # trial 0
    adam_beta1: 0.5  # trial 0
    adam_beta2: 0.9999  # trial 0
    adam_eps: 1.8680357711025665e-08  # trial 0
    head_gain: 0.6111447969124154  # trial 0
    phase_lr_scale: 247.63985677353782  # trial 0
    iw_clip: null  # trial 0
    phase_logits: tied  # trial 0
    lr_floor: 0.1  # trial 0
    flight: cartesian  # trial 0
    observation: relative  # trial 0
    offset_scale: 100.0  # trial 0
