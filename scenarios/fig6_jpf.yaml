# Paper Fig 6: a JPF at joint 2 of arm 1 from t = 1 s (the reading is 0.2 rad off); the kinematic FDI
# isolates it and the fault-free controller goes on with the joint's estimate (§5.1).
duration: 5.0
seed: 0
plant: {arms: 2, load_mass: 0.45}
trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0}
faults:
  - {kind: JPF, arm: 1, joint: 2, onset: 1.0, mode: bias, magnitude: 0.2}
