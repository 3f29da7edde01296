# tuned-beyond-paper's FedPG-AP entry (trial 6 of the relative observation's study, with the tied phase
# vector, lr_floor 0.1 and offset_scale 100) under every native method's name: the --baseline (trial 0)
# of the studies of FedPG-NP, -FP and SVRPG with --offset-scale 100 --phase-logits tied --lr-floor 0.1
# (docs/tuning.md). tied-start.yml is the same without offset_scale.
SAGIN-Hotspot-v0:
  fedpg-np:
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
    lr_floor: 0.1
    flight: cartesian
    observation: relative
    offset_scale: 100.0
  fedpg-fp:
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
    lr_floor: 0.1
    flight: cartesian
    observation: relative
    offset_scale: 100.0
  svrpg:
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
    lr_floor: 0.1
    flight: cartesian
    observation: relative
    offset_scale: 100.0
