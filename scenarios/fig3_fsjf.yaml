# Paper Figs 3-5: a free-swinging joint fault at joint 1 of arm 1 from t = 1 s, 0.45 kg load. The neural
# FDI declares it; the supervisor replans from the current load velocity (no brakes) and switches to the
# passive-joint controller (§5.2), as in the paper's run. Also the embedded default of `coopft simulate`.
duration: 5.0
seed: 0
plant: {arms: 2, load_mass: 0.45}
trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0}
faults:
  - {kind: FSJF, arm: 1, joint: 1, onset: 1.0}
reconfiguration: current_velocity
