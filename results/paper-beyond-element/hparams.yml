# Pinned: the settings of results/paper-beyond-element, the evaluation grid run on trial 4 of FedPG-AP's
# study with every option (FedPG-AP only; the other entries are the shipped file's). Trial 4 stayed
# the study's best when it ended (16 trials) and is not shipped: its margin on the tuning seeds is
# inside the repeat spread and its sampled policy is far worse there (docs/tuning.md, item 2). The
# header below is the one it had while it was briefly the shipped file.
# FedPG-AP with the options beyond the paper (docs/studies.md, "What holds the learned policies
# back"): the env's Cartesian flight (flight: cartesian), the users' offsets from the UAV in the state,
# read on 100 m (observation: relative, offset_scale), factored credit with the flight's reward-to-go
# baselined per slot (credit: factored-slot), the RIS phases as one learned vector with its own step
# size, tied across the elements (phase_logits: tied, phase_lr_scale), its element offsets on a tenth
# of the phase step (element_lr_scale), the linear head, and every step size decaying linearly to
# 0.1 x over the run (lr_floor). FedPG-AP's values are trial 4 of `sagin-fed tune --method fedpg-ap
# --head linear --credit factored-slot --flight cartesian --observation relative --offset-scale 100
# --phase-logits tied --element-lr-scale 0.1 --lr-floor 0.1 --trials 16 --workers 2 --out
# results/tuning --baseline results/tuning/pilots/element0.1.yml` on the tuning federations and
# seeds 100-102 only: 1122/965/1189 kbps, mean 1091.8, the best of the 6 trials finished when it
# shipped (trial 0, the previous file's values with element_lr_scale 0.1: mean 1081.7). The study is
# not finished. FedPG-NP, -FP and SVRPG keep the previous file's values (FedPG-AP's trial 6 of the
# relative observation's study, with the tied vector, the decay and the offsets on 100 m added after
# pilots), until their own studies end (SVRPG has no nodes' step).
# `--hparams tuned-beyond-paper` or `--credit factored-slot` picks it. The local learners have no
# entry: they keep the budget's settings. The file's previous versions are
# results/paper-beyond-offset/hparams.yml (FedPG-AP on trial 6's values too),
# results/paper-beyond-tied/hparams.yml (the offsets on the half-widths),
# results/paper-beyond-relative/hparams.yml (a constant, untied vector and step size) and
# results/paper-beyond/hparams.yml (three options, the sigmoid head).
SAGIN-Hotspot-v0:
  fedpg-ap:  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4: 1091.8 kbps, the mean of 1122/965/1189 on tuning seeds 100/101/102
    head: linear  # the study's head: linear, which beat the paper's sigmoid with these options in pilots (docs/tuning.md)
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.00030043583785920334  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4 (tied: the nodes take the same step)
    gamma: 0.995  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4
    iw_clip: 2.3545210651297124  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4
    adam_beta1: 0.9  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4
    adam_beta2: 0.999  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4
    adam_eps: 9.148898347168616e-05  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4
    head_gain: 0.032425952848348864  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4
    phase_lr_scale: 115.39875682936615  # study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-tied-element0.1-floor0.1-paper, trial 4
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's
    element_lr_scale: 0.1  # beyond the paper: the tied vector's element offsets on a tenth of the phase step; the study's, after pilots on tuning seeds 100/101/102 (results/tuning/pilots/element0.1.yml)
    lr_floor: 0.1  # beyond the paper: the step sizes decay linearly to 0.1 x over the run; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m, d / max(100 m, |d|); the study's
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
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's was constant, tied after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    lr_floor: 0.1  # beyond the paper: the step sizes decay linearly to 0.1 x over the run; the study's were constant, decayed after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m, d / max(100 m, |d|); the study's were on the half-widths, 100 m chosen of 50/100/200 in pilots on tuning seeds 100/101/102 (results/tuning/pilots/offset_scale.jsonl)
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
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's was constant, tied after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    lr_floor: 0.1  # beyond the paper: the step sizes decay linearly to 0.1 x over the run; the study's were constant, decayed after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m, d / max(100 m, |d|); the study's were on the half-widths, 100 m chosen of 50/100/200 in pilots on tuning seeds 100/101/102 (results/tuning/pilots/offset_scale.jsonl)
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
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's was constant, tied after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    lr_floor: 0.1  # beyond the paper: the step sizes decay linearly to 0.1 x over the run; the study's were constant, decayed after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m, d / max(100 m, |d|); the study's were on the half-widths, 100 m chosen of 50/100/200 in pilots on tuning seeds 100/101/102 (results/tuning/pilots/offset_scale.jsonl)
