# Hyperparameters of `sagin-fed train` and `sagin-fed run` (the default, --hparams tuned), in RL
# Zoo's layout: env key -> method -> settings (sb3_fed/experiments/hparams.py). The paper's
# estimator and env (joint credit, the sigmoid head of Sec. V.A); only what the paper leaves open
# is set here; N, K, M, C, T, the network, B, b and the 30,000 traces are the budget's.
#
# FedPG-AP's values are trial 13 of `sagin-fed tune --method fedpg-ap --head sigmoid --credit
# joint --trials 16 --workers 2 --out results/tuning` (study fedpg-ap-sigmoid-joint-paper: 9
# complete and 7 pruned trials), on the tuning federations and training seeds 100-102 only, never
# on the evaluation seeds 0-4: 636.8 kbps, the mean of 795/460/655, against 287.0 (553/214/94) for
# this file's previous pilot values (lr 1e-2, gamma 0.99, iw_clip 10, Adam (0.9, 0.999, 1e-5), head
# gain 0.01; the study's trial 0). Its sampled policy's training reward at the end (333/219/267)
# is not below theirs (258/219/268). Shipped on 2026-12-25 (docs/tuning.md, "What ships").
# FedPG-NP, FedPG-FP and SVRPG take FedPG-AP's values: they have no study of their own with the
# paper's estimator (their studies ran with the options beyond the paper, tuned-beyond-paper.yml).
# The values are tied (one step size), so SVRPG, which has no nodes' step, takes the same one.
# The local learners (ppo-local, a2c-local) have no entry: they keep the budget's settings.
SAGIN-Hotspot-v0:
  fedpg-ap:  # study fedpg-ap-sigmoid-joint-paper, trial 13: 636.8 kbps, the mean of 795/460/655 on tuning seeds 100/101/102 (the pilot values, trial 0: 287.0)
    head: sigmoid  # the paper's "Sigmoid output" (Sec. V.A); the study's (fixed for it)
    credit: joint  # the paper's estimator (Alg. 1); the study's (fixed for it)
    learning_rate: 0.026889142274506866  # study fedpg-ap-sigmoid-joint-paper, trial 13 (tied: the nodes take the same step)
    gamma: 0.995  # study fedpg-ap-sigmoid-joint-paper, trial 13
    iw_clip: null  # study fedpg-ap-sigmoid-joint-paper, trial 13 (no truncation)
    adam_beta1: 0.9  # study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_beta2: 0.9999  # study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_eps: 1.757809858588351e-06  # study fedpg-ap-sigmoid-joint-paper, trial 13
    head_gain: 0.13592773334295358  # study fedpg-ap-sigmoid-joint-paper, trial 13
  fedpg-np:  # FedPG-AP's trial 13, not measured for FedPG-NP
    head: sigmoid  # the paper's head (Sec. V.A)
    credit: joint  # the paper's estimator
    learning_rate: 0.026889142274506866  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13 (tied)
    gamma: 0.995  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    iw_clip: null  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13 (no truncation)
    adam_beta1: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_beta2: 0.9999  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_eps: 1.757809858588351e-06  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    head_gain: 0.13592773334295358  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
  fedpg-fp:  # FedPG-AP's trial 13, not measured for FedPG-FP
    head: sigmoid  # the paper's head (Sec. V.A)
    credit: joint  # the paper's estimator
    learning_rate: 0.026889142274506866  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13 (tied)
    gamma: 0.995  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    iw_clip: null  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13 (no truncation)
    adam_beta1: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_beta2: 0.9999  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_eps: 1.757809858588351e-06  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    head_gain: 0.13592773334295358  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
  svrpg:  # FedPG-AP's trial 13, not measured for SVRPG (its one step size is FedPG-AP's tied step)
    head: sigmoid  # the paper's head (Sec. V.A)
    credit: joint  # the paper's estimator
    learning_rate: 0.026889142274506866  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13 (tied)
    gamma: 0.995  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    iw_clip: null  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13 (no truncation)
    adam_beta1: 0.9  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_beta2: 0.9999  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    adam_eps: 1.757809858588351e-06  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
    head_gain: 0.13592773334295358  # FedPG-AP's: study fedpg-ap-sigmoid-joint-paper, trial 13
