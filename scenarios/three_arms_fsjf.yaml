# Three arms (m odd: eq 22) and a free-swinging joint at joint 2 of arm 3 from t = 1 s; the 3-arm neural
# FDI model declares it and the passive-joint law (§5.2) takes over.
duration: 4.0
seed: 0
plant: {arms: 3, load_mass: 0.45}
trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0}
faults:
  - {kind: FSJF, arm: 3, joint: 2, onset: 1.0}
