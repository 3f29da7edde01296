# The settings of results/paper-beyond and results/paper/byzantine: sb3_fed/hparams/tuned-beyond-paper.yml as it
# was until 2026-12-21 (the three options, sigmoid head). Kept here so that those runs resume and
# reproduce with --hparams results/paper-beyond/hparams.yml after the shipped file moved on.
# FedPG-AP with the three options beyond the paper (docs/studies.md, "What holds the learned
# policies back"): the env's Cartesian flight (flight: cartesian), factored credit with the flight's
# reward-to-go baselined per slot (credit: factored-slot) and the RIS phases as one learned vector
# with its own step size (phase_logits: constant, phase_lr_scale). Chosen by `sagin-fed tune --method
# fedpg-ap --head sigmoid --credit factored-slot --flight cartesian --phase-logits constant --trials
# 16 --workers 2 --out results/tuning --baseline results/tuning/pilots/options-baseline.yml` on the
# tuning federations and seeds 100-102 only (16 of 16 trials finished when written; trial 0
# is the pilots' settings). `--hparams tuned-beyond-paper` or `--credit factored-slot` picks it. Only
# FedPG-AP has been tuned with these options. FedPG-NP, -FP and SVRPG take FedPG-AP's values until their
# own options studies end (FedPG-NP's study measured them as its trial 0; -FP's and SVRPG's are
# unmeasured). The local learners have no entry: they keep the budget's settings.
SAGIN-Hotspot-v0:
  fedpg-ap:  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15: 820.6 kbps, the mean of 836/769/856 on tuning seeds 100/101/102
    head: sigmoid  # the paper's Sigmoid output (Sec. V.A); the study's head
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.00012876814977002426  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    local_learning_rate: 0.007481386288874242  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    gamma: 0.9  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    iw_clip: 2.778011302014682  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta1: 0.5  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta2: 0.999  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_eps: 4.4644308422458653e-07  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    head_gain: 0.1662846398099364  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_lr_scale: 423.65763020410554  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
  fedpg-np:  # FedPG-AP's trial 15, unchanged: FedPG-NP's own options study measured it as its trial 0, 796.1 kbps (804/728/857 on tuning seeds 100/101/102); that study is in progress
    head: sigmoid  # the paper's Sigmoid output (Sec. V.A); the study's head
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.00012876814977002426  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    local_learning_rate: 0.007481386288874242  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    iw_clip: 2.778011302014682  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta2: 0.999  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_eps: 4.4644308422458653e-07  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    head_gain: 0.1662846398099364  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_lr_scale: 423.65763020410554  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
  fedpg-fp:  # FedPG-AP's trial 15, unchanged and not measured for FedPG-FP (tuning seeds 100/101/102 are FedPG-AP's); its own options study is to come
    head: sigmoid  # the paper's Sigmoid output (Sec. V.A); the study's head
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.00012876814977002426  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    local_learning_rate: 0.007481386288874242  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    iw_clip: 2.778011302014682  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta2: 0.999  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_eps: 4.4644308422458653e-07  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    head_gain: 0.1662846398099364  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_lr_scale: 423.65763020410554  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
  svrpg:  # FedPG-AP's trial 15, unchanged and not measured for SVRPG (tuning seeds 100/101/102 are FedPG-AP's); its own options study is to come
    head: sigmoid  # the paper's Sigmoid output (Sec. V.A); the study's head
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.00012876814977002426  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    iw_clip: 2.778011302014682  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_beta2: 0.999  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    adam_eps: 4.4644308422458653e-07  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    head_gain: 0.1662846398099364  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_lr_scale: 423.65763020410554  # FedPG-AP's: study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 15
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
