# Pilot: offset100.yml (tuned-beyond-paper's FedPG-AP entry) with every step size decaying to 0.01 x instead of 0.1 x (lr_floor: 0.01).
SAGIN-Hotspot-v0:
  fedpg-ap:
    head: linear
    credit: factored-slot
    learning_rate: 0.0007338528297475621
    gamma: 0.9
    iw_clip: null
    adam_beta1: 0.5
    adam_beta2: 0.9999
    adam_eps: 1.8680357711025665e-08
    head_gain: 0.6111447969124154
    phase_lr_scale: 247.63985677353782
    phase_logits: tied
    flight: cartesian
    observation: relative

    lr_floor: 0.01
    offset_scale: 100.0
