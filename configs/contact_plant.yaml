# The compliant-contact cross-check plant with its defaults (docs/contact_plant.md):
#   drake-prosthesis simulate --scenario paper-sim --controller id-clf-qp-ff --config configs/contact_plant.yaml
plant: {kind: multibody-contact}
