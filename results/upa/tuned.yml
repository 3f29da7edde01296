# FedPG-AP in the planar-array scene (los: upa, handover: elevation; docs/results.md, "Planar-array
# line of sight"): the best trial of `sagin-fed tune --method fedpg-ap --head linear --credit
# factored-slot --flight cartesian --observation relative --offset-scale 100 --los upa --handover
# elevation --lr-floor 0.1 --trials 16 --workers 2 --out results/tuning --baseline
# results/tuning/pilots/upa-baseline.yml`, chosen on the tuning federations and seeds 100-102 only
# (its best.yml, copied unchanged). Validated on the evaluation seeds 0-4 in results/upa/validation
# (results/upa/README.md). Not shipped with the package: the learned policies stay near
# aligned-hover here, far below the CSI oracle.
SAGIN-Hotspot-v0:
  fedpg-ap:  # sagin-fed tune study fedpg-ap-linear-factored-slot-cartesian-relative-offset100-upa-elevation-floor0.1-paper: best of 14 complete and 2 pruned trials (trial 5), mean validated rate 5.518 kbps on tuning seeds 100, 101, 102
    head: linear  # trial 5
    credit: factored-slot  # trial 5
    learning_rate: 0.0013024466211484168  # trial 5
    local_learning_rate: 0.00010000971820570686  # trial 5
    gamma: 1.0  # trial 5
    iw_clip: 94.08487139487457  # trial 5
    adam_beta1: 0.0  # trial 5
    adam_beta2: 0.99  # trial 5
    adam_eps: 1.8378788648845433e-08  # trial 5
    head_gain: 0.5197962972508738  # trial 5
    lr_floor: 0.1  # trial 5
    flight: cartesian  # trial 5
    observation: relative  # trial 5
    offset_scale: 100.0  # trial 5
    los: upa  # trial 5
    handover: elevation  # trial 5
