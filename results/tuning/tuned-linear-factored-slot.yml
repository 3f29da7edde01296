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
  fedpg-np:  # sagin-fed tune study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper: best of 15 complete and 1 pruned trials (trial 19), mean validated rate 1081 kbps on tuning seeds 100, 101, 102
    head: linear
    credit: factored-slot
    learning_rate: 0.0004229641791701478
    local_learning_rate: 0.033613849508107946
    gamma: 0.9
    iw_clip: 3.7356614889048587
    adam_beta1: 0.9
    adam_beta2: 0.999
    adam_eps: 1.321919948655901e-08
    head_gain: 0.023026150532720138
    phase_lr_scale: 760.4231404584865
    phase_logits: tied
    lr_floor: 0.1
    flight: cartesian
    observation: relative
    offset_scale: 100.0
