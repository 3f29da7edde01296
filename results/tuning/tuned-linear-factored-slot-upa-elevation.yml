SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-upa-elevation-floor0.1-paper: best of 14 complete and 2 pruned trials (trial 5), mean validated rate 5.518 kbps on tuning seeds 100, 101, 102
    head: linear
    credit: factored-slot
    learning_rate: 0.0013024466211484168
    local_learning_rate: 0.00010000971820570686
    gamma: 1.0
    iw_clip: 94.08487139487457
    adam_beta1: 0.0
    adam_beta2: 0.99
    adam_eps: 1.8378788648845433e-08
    head_gain: 0.5197962972508738
    lr_floor: 0.1
    flight: cartesian
    observation: relative
    offset_scale: 100.0
    los: upa
    handover: elevation
