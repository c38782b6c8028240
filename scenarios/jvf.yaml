# A velocity sensor fault (JVF, 0.5 rad/s bias) at joint 3 of arm 2 from t = 1 s: the kinematic FDI isolates
# it by eq 9 and substitutes the joint's estimate (§5.1); the fault-free law goes on.
duration: 5.0
seed: 0
plant: {arms: 2, load_mass: 0.45}
trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0}
faults:
  - {kind: JVF, arm: 2, joint: 3, onset: 1.0, mode: bias, magnitude: 0.5}
