# The compliant-contact plant near its rigid limit (0.08 mm under body weight, no rebound):
# id-clf-qp-ff walks the hybrid plant's gait on it (docs/contact_plant.md).
#   drake-prosthesis simulate --scenario paper-sim --controller id-clf-qp-ff --steps 10 --config configs/contact_plant_near_rigid.yaml
plant: {kind: multibody-contact}
contact: {point_stiffness_n_per_m: 10000000.0, dissipation_s_per_m: 50.0}
