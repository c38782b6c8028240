# A locked joint (LJF) at joint 1 of arm 2 from t = 1.2 s: the neural FDI declares it and the supervisor
# replans to the nearest reachable goal and switches to the locked-joint law (§5.3).
duration: 5.0
seed: 0
plant: {arms: 2, load_mass: 0.45}
trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0}
faults:
  - {kind: LJF, arm: 2, joint: 1, onset: 1.2}
