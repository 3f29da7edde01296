SAGIN-Hotspot-v0:
  fedpg-np:  # sagin-fed tune study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper: best of 15 complete and 1 pruned trials (trial 19), mean validated rate 1081 kbps on tuning seeds 100, 101, 102
    head: linear  # trial 19
    credit: factored-slot  # trial 19
    learning_rate: 0.0004229641791701478  # trial 19
    local_learning_rate: 0.033613849508107946  # trial 19
    gamma: 0.9  # trial 19
    iw_clip: 3.7356614889048587  # trial 19
    adam_beta1: 0.9  # trial 19
    adam_beta2: 0.999  # trial 19
    adam_eps: 1.321919948655901e-08  # trial 19
    head_gain: 0.023026150532720138  # trial 19
    phase_lr_scale: 760.4231404584865  # trial 19
    phase_logits: tied  # trial 19
    lr_floor: 0.1  # trial 19
    flight: cartesian  # trial 19
    observation: relative  # trial 19
    offset_scale: 100.0  # trial 19
