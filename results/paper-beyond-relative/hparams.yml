# The settings of results/paper-beyond-relative: sb3_fed/hparams/tuned-beyond-paper.yml as it was on
# 2026-12-21 (the four options, the constant phase vector, a constant step size). Kept here so that those runs resume and
# reproduce with --hparams results/paper-beyond-relative/hparams.yml after the shipped file moved on.
# FedPG-AP with the four options beyond the paper (docs/studies.md, "What holds the learned
# policies back"): the env's Cartesian flight (flight: cartesian), the users' offsets from the UAV in
# the state (observation: relative), factored credit with the flight's reward-to-go baselined per slot
# (credit: factored-slot) and the RIS phases as one learned vector with its own step size
# (phase_logits: constant, phase_lr_scale), with the linear head. Chosen by `sagin-fed tune --method
# fedpg-ap --head linear --credit factored-slot --flight cartesian --observation relative
# --phase-logits constant --trials 16 --workers 2 --out results/tuning --baseline
# results/tuning/pilots/options-linear-relative.yml` on the tuning federations and seeds 100-102 only
# (13 complete and 3 pruned trials; trial 0 is the pilot's settings). `--hparams tuned-beyond-paper`
# or `--credit factored-slot` picks it. Only FedPG-AP has been tuned with these options: FedPG-NP, -FP
# and SVRPG take FedPG-AP's values (SVRPG has no nodes' step). The local learners have no entry: they
# keep the budget's settings. The previous version of this file (three options, the sigmoid head) is
# results/paper-beyond/hparams.yml.
SAGIN-Hotspot-v0:
  fedpg-ap:  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6: 960.6 kbps, the mean of 1031/836/1015 on tuning seeds 100/101/102
    head: linear  # the study's head: linear, which beat the paper's sigmoid with these options in pilots (docs/tuning.md)
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.0007338528297475621  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (tied: the nodes take the same step)
    gamma: 0.9  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    iw_clip: null  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (no truncation)
    adam_beta1: 0.5  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_beta2: 0.9999  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_eps: 1.8680357711025665e-08  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    head_gain: 0.6111447969124154  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_lr_scale: 247.63985677353782  # study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
  fedpg-np:  # FedPG-AP's trial 6, unchanged and not measured for FedPG-NP (tuning seeds 100/101/102 are FedPG-AP's)
    head: linear  # the study's head: linear, which beat the paper's sigmoid with these options in pilots (docs/tuning.md)
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.0007338528297475621  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (tied: the nodes take the same step)
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    iw_clip: null  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (no truncation)
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_beta2: 0.9999  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_eps: 1.8680357711025665e-08  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    head_gain: 0.6111447969124154  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_lr_scale: 247.63985677353782  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
  fedpg-fp:  # FedPG-AP's trial 6, unchanged and not measured for FedPG-FP (tuning seeds 100/101/102 are FedPG-AP's)
    head: linear  # the study's head: linear, which beat the paper's sigmoid with these options in pilots (docs/tuning.md)
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.0007338528297475621  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (tied: the nodes take the same step)
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    iw_clip: null  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (no truncation)
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_beta2: 0.9999  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_eps: 1.8680357711025665e-08  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    head_gain: 0.6111447969124154  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_lr_scale: 247.63985677353782  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
  svrpg:  # FedPG-AP's trial 6, unchanged and not measured for SVRPG (tuning seeds 100/101/102 are FedPG-AP's)
    head: linear  # the study's head: linear, which beat the paper's sigmoid with these options in pilots (docs/tuning.md)
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.0007338528297475621  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (tied: the nodes take the same step)
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    iw_clip: null  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6 (no truncation)
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_beta2: 0.9999  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    adam_eps: 1.8680357711025665e-08  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    head_gain: 0.6111447969124154  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_lr_scale: 247.63985677353782  # FedPG-AP's: study fedpg-ap-linear-factored-slot-cartesian-relative-constant-paper, trial 6
    phase_logits: constant  # beyond the paper: one learned phase vector; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
