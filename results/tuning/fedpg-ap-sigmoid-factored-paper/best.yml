SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-sigmoid-factored-paper: best of 13 complete and 3 pruned trials (trial 12), mean validated rate 567.5 kbps on tuning seeds 100, 101, 102
    head: sigmoid  # trial 12
    credit: factored  # trial 12
    learning_rate: 0.00034730010921729573  # trial 12
    local_learning_rate: 0.04870592995720526  # trial 12
    gamma: 0.9  # trial 12
    adam_beta1: 0.5  # trial 12
    adam_beta2: 0.999  # trial 12
    adam_eps: 0.0006572752282600785  # trial 12
    head_gain: 0.13768172270480786  # trial 12
    iw_clip: null  # trial 12
