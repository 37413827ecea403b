# A tiny study for a quick look (and the shape of the tests' spec): 2 subjects
# x 2 controllers, one step each.
name: tiny
scenario: paper-hardware
height_m: {values: [1.75]}
mass_kg: {values: [75.0, 80.0]}
controllers: [pd, id-clf-qp-fest]
steps: 1
max_sim_time_s: 0.3
