# The Fig 3 case on the realistic plant profile (stiction, brake delay, actuator errors, per-run spread,
# F/T bias and drift, a random start pose) with the detectors trained for it.
duration: 5.0
seed: 0
plant: {arms: 2, load_mass: 0.45, profile: realistic}
trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0}
faults:
  - {kind: FSJF, arm: 1, joint: 1, onset: 1.0}
reconfiguration: current_velocity
