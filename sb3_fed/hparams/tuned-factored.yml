# `--credit factored` (sb3_fed/credit.py, docs/modules/credit.md): the phases credited with their
# own slot's reward. Beyond the paper: the paper's estimator (credit joint, tuned.yml) stays the
# default for reproducing its figures. Layout: env key -> method -> settings (hparams.py).
#
# FedPG-AP's values are trial 12 of `sagin-fed tune --method fedpg-ap --head sigmoid --credit
# factored --trials 16 --workers 2 --out results/tuning` (study fedpg-ap-sigmoid-factored-paper: 13
# complete and 3 pruned trials), on the tuning federations and training seeds 100-102 only, never
# on the evaluation seeds 0-4: 567.5 kbps, the mean of 648/489/566, against 357.5 (771/258/43) for
# this file's previous pilot values (lr 1e-2 tied, gamma 0.99, iw_clip 10, Adam (0.9, 0.999,
# 1e-5), head gain 0.01; the study's trial 0). Its sampled policy's training reward at the end
# (1,753/1,320/1,183, mean 1,419) is not below theirs (924/1,268/1,481, mean 1,224). Shipped on
# 2026-12-25 (docs/tuning.md, "What ships"). FedPG-NP and FedPG-FP take FedPG-AP's values (no study
# of their own with this estimator). SVRPG has one step size, and trial 12's two differ (the
# master's 3.5e-4, the nodes' 4.9e-2): it takes the nodes', with FedPG-AP's other values, after a
# pilot of both on tuning seed 100 (results/tuning/pilots/svrpg-factored-step; 10 fresh
# environments per node, the tuner's validation): 629.6 kbps with the nodes' step, 226.6 with the
# master's. The local learners have their own loss: no credit, no entry.
SAGIN-Hotspot-v0:
  fedpg-ap:  # study fedpg-ap-sigmoid-factored-paper, trial 12: 567.5 kbps, the mean of 648/489/566 on tuning seeds 100/101/102 (the pilot values, trial 0: 357.5)
    head: sigmoid  # the paper's head (Sec. V.A); the study's (fixed for it)
    credit: factored  # beyond the paper: the phases credited with their own slot's reward; the study's (fixed for it)
    learning_rate: 0.00034730010921729573  # study fedpg-ap-sigmoid-factored-paper, trial 12 (the master's)
    local_learning_rate: 0.04870592995720526  # study fedpg-ap-sigmoid-factored-paper, trial 12 (the nodes', separate)
    gamma: 0.9  # study fedpg-ap-sigmoid-factored-paper, trial 12
    iw_clip: null  # study fedpg-ap-sigmoid-factored-paper, trial 12 (no truncation)
    adam_beta1: 0.5  # study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_beta2: 0.999  # study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_eps: 0.0006572752282600785  # study fedpg-ap-sigmoid-factored-paper, trial 12
    head_gain: 0.13768172270480786  # study fedpg-ap-sigmoid-factored-paper, trial 12
  fedpg-np:  # FedPG-AP's trial 12, not measured for FedPG-NP
    head: sigmoid  # the paper's head (Sec. V.A)
    credit: factored  # FedPG-AP's study's estimator
    learning_rate: 0.00034730010921729573  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12 (the master's)
    local_learning_rate: 0.04870592995720526  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12 (the nodes')
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    iw_clip: null  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12 (no truncation)
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_beta2: 0.999  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_eps: 0.0006572752282600785  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    head_gain: 0.13768172270480786  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
  fedpg-fp:  # FedPG-AP's trial 12, not measured for FedPG-FP
    head: sigmoid  # the paper's head (Sec. V.A)
    credit: factored  # FedPG-AP's study's estimator
    learning_rate: 0.00034730010921729573  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12 (the master's)
    local_learning_rate: 0.04870592995720526  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12 (the nodes')
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    iw_clip: null  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12 (no truncation)
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_beta2: 0.999  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_eps: 0.0006572752282600785  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    head_gain: 0.13768172270480786  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
  svrpg:  # FedPG-AP's trial 12 with the nodes' step as its one step size: tuning seed 100, 629.6 kbps (the master's step: 226.6)
    head: sigmoid  # the paper's head (Sec. V.A)
    credit: factored  # FedPG-AP's study's estimator
    learning_rate: 0.04870592995720526  # FedPG-AP's nodes': study fedpg-ap-sigmoid-factored-paper, trial 12; chosen over the master's in a pilot on tuning seed 100
    gamma: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    iw_clip: null  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12 (no truncation)
    adam_beta1: 0.5  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_beta2: 0.999  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    adam_eps: 0.0006572752282600785  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
    head_gain: 0.13768172270480786  # FedPG-AP's: study fedpg-ap-sigmoid-factored-paper, trial 12
