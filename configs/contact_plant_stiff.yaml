# The compliant-contact plant, stiffer and more dissipative than Drake's default estimate
# (0.8 mm under body weight, no rebound): the setting on which id-clf-qp-ff walks 10 steps
# (docs/contact_plant.md).
#   drake-prosthesis simulate --scenario paper-sim --controller id-clf-qp-ff --steps 10 --config configs/contact_plant_stiff.yaml
plant: {kind: multibody-contact}
contact: {point_stiffness_n_per_m: 1000000.0, dissipation_s_per_m: 50.0}
