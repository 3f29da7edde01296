# FedPG-AP with the options beyond the paper (docs/studies.md, "What holds the learned policies
# back"): the env's Cartesian flight (flight: cartesian), the users' offsets from the UAV in the state
# (observation: relative), factored credit with the flight's reward-to-go baselined per slot
# (credit: factored-slot), the RIS phases as one learned vector with its own step size, tied across
# the elements (phase_logits: tied, phase_lr_scale), the linear head, every step size decaying
# linearly to 0.1 x over the run (lr_floor), and the users' offsets read on 100 m (offset_scale).
# The step sizes, gamma, iw_clip, Adam's settings, the head gain and the phase step are trial 6
# of `sagin-fed tune --method fedpg-ap --head linear --credit factored-slot --flight cartesian
# --observation relative --phase-logits constant --trials 16 --workers 2 --out results/tuning
# --baseline results/tuning/pilots/options-linear-relative.yml` on the tuning federations and seeds
# 100-102 only (13 complete and 3 pruned trials; trial 0 is the pilot's settings). The tied vector
# and the decay were added to trial 6 after pilots on the same tuning seeds
# (results/tuning/pilots/tied-decay.yml: 1054/915/1125 kbps, mean 1031, against trial 6's
# 1031/836/1015, mean 961), and the offset scale after pilots on them too (100 m of 50, 100 and 200:
# 1115/949/1178, mean 1081; results/tuning/pilots/offset_scale.py and offset100.yml).
# `--hparams tuned-beyond-paper` or `--credit factored-slot` picks it. FedPG-AP and FedPG-NP have been
# tuned with these options (FedPG-NP's study, 16 trials on the same tuning seeds, started from
# FedPG-AP's values). FedPG-FP keeps FedPG-AP's values: its own study (16 settings) found none better
# by more than repeated runs differ. SVRPG keeps FedPG-AP's values (it has no nodes' step): its own
# study (16 trials, started from them) found none better, trial 0 (these values) its best at 1,032 kbps.
# A2C as the local learner (a2c-local) has its own study with the env's options and the tied vector
# (16 trials on the same tuning seeds; its entry added on 2026-12-25), and so has PPO as the local
# learner (ppo-local; 16 trials, PPO's clip range searched too; its entry added on 2026-12-25).
# The file's previous versions are results/paper-beyond-offset/hparams.yml (FedPG-NP on FedPG-AP's values),
# results/paper-beyond-tied/hparams.yml (the offsets on the half-widths),
# results/paper-beyond-relative/hparams.yml (a constant, untied vector and step size) and
# results/paper-beyond/hparams.yml (three options, the sigmoid head).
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
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's was constant, tied after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    lr_floor: 0.1  # beyond the paper: the step sizes decay linearly to 0.1 x over the run; the study's were constant, decayed after pilots on tuning seeds 100/101/102 (results/tuning/pilots/tied-decay.yml)
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m, d / max(100 m, |d|); the study's were on the half-widths, 100 m chosen of 50/100/200 in pilots on tuning seeds 100/101/102 (results/tuning/pilots/offset_scale.jsonl)
  fedpg-np:  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19: 1080.7 kbps, the mean of 1120/948/1174 on tuning seeds 100/101/102 (FedPG-AP's values, trial 0: 1053.7), its training reward within 1 % of theirs
    head: linear  # the study's (fixed for the study, as FedPG-AP's)
    credit: factored-slot  # beyond the paper: factored credit, the flight's reward-to-go baselined per slot; the study's
    learning_rate: 0.0004229641791701478  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19 (the master's)
    local_learning_rate: 0.033613849508107946  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19 (the nodes', separate)
    gamma: 0.9  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19
    iw_clip: 3.7356614889048587  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19
    adam_beta1: 0.9  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19
    adam_beta2: 0.999  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19
    adam_eps: 1.321919948655901e-08  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19
    head_gain: 0.023026150532720138  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19
    phase_lr_scale: 760.4231404584865  # study fedpg-np-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 19
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's
    lr_floor: 0.1  # beyond the paper: the step sizes decay linearly to 0.1 x over the run; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m; the study's
  fedpg-fp:  # FedPG-AP's trial 6, unchanged: trial 0 of study fedpg-fp-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, 1073.2 kbps (1104/940/1175 on tuning seeds 100/101/102); the study's best (trial 14, 1084.3) is within the repeat spread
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
  svrpg:  # FedPG-AP's trial 6, unchanged: the best of SVRPG's own study with these options (study svrpg-linear-factored-slot-cartesian-relative-offset100-tied-floor0.1-paper, trial 0: 1032.1 kbps, the mean of 1034/913/1149 on tuning seeds 100/101/102; the runner-up, trial 20, 1030.4)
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
  a2c-local:  # study a2c-local-cartesian-relative-offset100-tied-paper, trial 18: 1036.2 kbps, the mean of 1085/916/1108 on tuning seeds 100/101/102 (16 trials: 14 complete, 2 pruned; the runner-up, trial 19, 998.0)
    learning_rate: 0.0014998059520343195  # study a2c-local-cartesian-relative-offset100-tied-paper, trial 18 (A2C's RMSprop step on every node)
    gamma: 0.95  # study a2c-local-cartesian-relative-offset100-tied-paper, trial 18
    ent_coef: 1.0648751526404864e-08  # study a2c-local-cartesian-relative-offset100-tied-paper, trial 18
    gae_lambda: 0.98  # study a2c-local-cartesian-relative-offset100-tied-paper, trial 18
    phase_lr_scale: 25.379880116483623  # study a2c-local-cartesian-relative-offset100-tied-paper, trial 18
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m; the study's
  ppo-local:  # study ppo-local-cartesian-relative-offset100-tied-paper, trial 14: 822.6 kbps, the mean of 846/698/924 on tuning seeds 100/101/102 (16 trials: 14 complete, 2 pruned; the runner-up, trial 7, 806.9)
    learning_rate: 0.00187676558794812  # study ppo-local-cartesian-relative-offset100-tied-paper, trial 14 (PPO's Adam step on every node)
    gamma: 0.9  # study ppo-local-cartesian-relative-offset100-tied-paper, trial 14
    ent_coef: 9.789827356448245e-08  # study ppo-local-cartesian-relative-offset100-tied-paper, trial 14
    gae_lambda: 1.0  # study ppo-local-cartesian-relative-offset100-tied-paper, trial 14
    clip_range: 0.1  # study ppo-local-cartesian-relative-offset100-tied-paper, trial 14
    phase_lr_scale: 28.86429748883449  # study ppo-local-cartesian-relative-offset100-tied-paper, trial 14
    phase_logits: tied  # beyond the paper: one learned phase vector, a row shared by the elements plus their offsets; the study's
    flight: cartesian  # beyond the paper: the env's Cartesian flight step; the study's
    observation: relative  # beyond the paper: the users' offsets from the UAV appended to the state; the study's
    offset_scale: 100.0  # beyond the paper: the users' offsets read on 100 m; the study's
