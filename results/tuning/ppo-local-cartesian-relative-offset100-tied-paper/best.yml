SAGIN-Hotspot-v0:
  ppo-local:  # sagin-fed tune study ppo-local-cartesian-relative-offset100-tied-paper: best of 14 complete and 2 pruned trials (trial 14), mean validated rate 822.6 kbps on tuning seeds 100, 101, 102
    learning_rate: 0.00187676558794812  # trial 14
    gamma: 0.9  # trial 14
    ent_coef: 9.789827356448245e-08  # trial 14
    gae_lambda: 1.0  # trial 14
    clip_range: 0.1  # trial 14
    phase_lr_scale: 28.86429748883449  # trial 14
    phase_logits: tied  # trial 14
    flight: cartesian  # trial 14
    observation: relative  # trial 14
    offset_scale: 100.0  # trial 14
