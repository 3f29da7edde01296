SAGIN-Hotspot-v0:
  a2c-local:  # sagin-fed tune study a2c-local-cartesian-relative-offset100-tied-paper: best of 14 complete and 2 pruned trials (trial 18), mean validated rate 1036 kbps on tuning seeds 100, 101, 102
    learning_rate: 0.0014998059520343195
    gamma: 0.95
    ent_coef: 1.0648751526404864e-08
    gae_lambda: 0.98
    phase_lr_scale: 25.379880116483623
    phase_logits: tied
    flight: cartesian
    observation: relative
    offset_scale: 100.0
  ppo-local:  # sagin-fed tune study ppo-local-cartesian-relative-offset100-tied-paper: best of 14 complete and 2 pruned trials (trial 14), mean validated rate 822.6 kbps on tuning seeds 100, 101, 102
    learning_rate: 0.00187676558794812
    gamma: 0.9
    ent_coef: 9.789827356448245e-08
    gae_lambda: 1.0
    clip_range: 0.1
    phase_lr_scale: 28.86429748883449
    phase_logits: tied
    flight: cartesian
    observation: relative
    offset_scale: 100.0
