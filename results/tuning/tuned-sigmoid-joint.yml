SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-sigmoid-joint-paper: best of 9 complete and 7 pruned trials (trial 13), mean validated rate 636.8 kbps on tuning seeds 100, 101, 102
    head: sigmoid
    credit: joint
    learning_rate: 0.026889142274506866
    gamma: 0.995
    adam_beta1: 0.9
    adam_beta2: 0.9999
    adam_eps: 1.757809858588351e-06
    head_gain: 0.13592773334295358
    iw_clip: null
