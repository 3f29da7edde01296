# The first trial of the options study: sagin-fed tune ... --baseline results/tuning/pilots/options-baseline.yml
SAGIN-Hotspot-v0:
  fedpg-ap:  # trial 12 of fedpg-ap-sigmoid-factored-paper (tuning seeds 100-102) with the three options and the pilots' phase step 300 (docs/tuning.md)
    head: sigmoid
    credit: factored-slot
    learning_rate: 0.00034730010921729573
    local_learning_rate: 0.04870592995720526
    gamma: 0.9
    adam_beta1: 0.5
    adam_beta2: 0.999
    adam_eps: 0.0006572752282600785
    head_gain: 0.13768172270480786
    phase_lr_scale: 300.0
    iw_clip: null
    phase_logits: constant
    flight: cartesian
