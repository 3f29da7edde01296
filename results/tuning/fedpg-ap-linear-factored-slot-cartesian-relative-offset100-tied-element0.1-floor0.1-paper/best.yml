SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper: best of 16 complete and 0 pruned trials (trial 4), mean validated rate 1092 kbps on tuning seeds 100, 101, 102
    head: linear  # trial 4
    credit: factored-slot  # trial 4
    learning_rate: 0.00030043583785920334  # trial 4
    gamma: 0.995  # trial 4
    iw_clip: 2.3545210651297124  # trial 4
    adam_beta1: 0.9  # trial 4
    adam_beta2: 0.999  # trial 4
    adam_eps: 9.148898347168616e-05  # trial 4
    head_gain: 0.032425952848348864  # trial 4
    phase_lr_scale: 115.39875682936615  # trial 4
    phase_logits: tied  # trial 4
    element_lr_scale: 0.1  # trial 4
    lr_floor: 0.1  # trial 4
    flight: cartesian  # trial 4
    observation: relative  # trial 4
    offset_scale: 100.0  # trial 4
