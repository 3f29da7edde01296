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
