# The first trial of the other native methods' options studies: `sagin-fed tune --method METHOD --head sigmoid
# --credit factored-slot --flight cartesian --phase-logits constant --trials 16 --workers 2 --out results/tuning
# --baseline results/tuning/pilots/options-start.yml` (docs/tuning.md)
SAGIN-Hotspot-v0:
  fedpg-np:  # FedPG-AP's best of the options study (trial 15), the first trial of this method's options study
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
    phase_lr_scale: 423.65763020410554
    phase_logits: constant
    flight: cartesian
  fedpg-fp:  # FedPG-AP's best of the options study (trial 15), the first trial of this method's options study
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
    phase_lr_scale: 423.65763020410554
    phase_logits: constant
    flight: cartesian
  svrpg:  # FedPG-AP's best of the options study (trial 15), the first trial of this method's options study
    head: sigmoid
    credit: factored-slot
    learning_rate: 0.00012876814977002426
    gamma: 0.9
    iw_clip: 2.778011302014682
    adam_beta1: 0.5
    adam_beta2: 0.999
    adam_eps: 4.4644308422458653e-07
    head_gain: 0.1662846398099364
    phase_lr_scale: 423.65763020410554
    phase_logits: constant
    flight: cartesian
