SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper: best of 16 complete and 0 pruned trials (trial 4), mean validated rate 1092 kbps on tuning seeds 100, 101, 102
    head: linear
    credit: factored-slot
    learning_rate: 0.00030043583785920334
    gamma: 0.995
    iw_clip: 2.3545210651297124
    adam_beta1: 0.9
    adam_beta2: 0.999
    adam_eps: 9.148898347168616e-05
    head_gain: 0.032425952848348864
    phase_lr_scale: 115.39875682936615
    phase_logits: tied
    element_lr_scale: 0.1
    lr_floor: 0.1
    flight: cartesian
    observation: relative
    offset_scale: 100.0
