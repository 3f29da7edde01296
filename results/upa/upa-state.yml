# FedPG-AP under los='upa', handover='elevation' (results/upa/README.md): the settings of
# sb3_fed/hparams/tuned-beyond-paper.yml (chosen with the all-ones LoS on tuning seeds 100-102), with the paper's state-dependent phase logits (phase_logits 'state', the phases' own step removed).
SAGIN-Hotspot-v0:
  fedpg-ap:
    head: sigmoid
    credit: factored-slot
    learning_rate: 0.00012876814977002426
    local_learning_rate: 0.007481386288874242
    gamma: 0.9
    iw_clip: 2.778011302014682
    adam_beta1: 0.5
    adam_beta2: 0.999
    adam_eps: 4.4644308422458653e-07
    head_gain: 0.1662846398099364
    flight: cartesian
