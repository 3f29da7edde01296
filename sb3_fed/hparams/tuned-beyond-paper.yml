# FedPG-AP with the three options beyond the paper (docs/tuning.md, "What holds the learned
# policies back"): the env's Cartesian flight (flight: cartesian), factored credit with the flight's
# reward-to-go baselined per slot (credit: factored-slot) and the RIS phases as one learned vector
# with its own step size (phase_logits: constant, phase_lr_scale). Chosen by `sagin-fed tune --method
# fedpg-ap --head sigmoid --credit factored-slot --flight cartesian --phase-logits constant --trials
# 16 --workers 2 --out results/tuning --baseline results/tuning/pilots/options-baseline.yml` on the
# tuning federations and seeds 100-102 only (5 of 16 trials finished when written; trial 0
# is the pilots' settings). `--hparams tuned-beyond-paper` or `--credit factored-slot` picks it. Only
# FedPG-AP has been tuned with these options: the other methods have no entry here yet.
SAGIN-Hotspot-v0:
  fedpg-ap:  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0: 722.8 kbps, the mean of 705/703/760 on tuning seeds 100/101/102
    head: sigmoid  # the paper's Sigmoid output (Sec. V.A); the study's head
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.00034730010921729573  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    local_learning_rate: 0.04870592995720526  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    gamma: 0.9  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    adam_beta1: 0.5  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    adam_beta2: 0.999  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    adam_eps: 0.0006572752282600785  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    head_gain: 0.13768172270480786  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    phase_lr_scale: 300.0  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    iw_clip: null  # study fedpg-ap-sigmoid-factored-slot-cartesian-constant-paper, trial 0
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
