# The first trial of the planar-array study (`sagin-fed tune --method fedpg-ap --head linear
# --credit factored-slot --flight cartesian --observation relative --offset-scale 100 --los upa
# --handover elevation --lr-floor 0.1 --baseline results/tuning/pilots/upa-baseline.yml ...`):
# FedPG-AP's shipped values of sb3_fed/hparams/tuned-beyond-paper.yml (chosen under the all-ones
# line of sight on tuning seeds 100-102), with the paper's state-dependent phase logits: under
# los='upa' the best phases change every slot, so a constant or tied vector cannot follow them
# (docs/results.md, "Planar-array line of sight").
SAGIN-Hotspot-v0:
  fedpg-ap:
    head: linear
    credit: factored-slot
    learning_rate: 0.0007338528297475621
    gamma: 0.9
    iw_clip: null
    adam_beta1: 0.5
    adam_beta2: 0.9999
    adam_eps: 1.8680357711025665e-08
    head_gain: 0.6111447969124154
    lr_floor: 0.1
    flight: cartesian
    observation: relative
    offset_scale: 100.0
    los: upa
    handover: elevation
