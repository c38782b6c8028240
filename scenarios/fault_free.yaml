# Fault-free: the nominal 3 s load motion under the hybrid motion/squeeze law (paper §2), two arms, 0.45 kg.
duration: 5.0
seed: 0
plant: {arms: 2, load_mass: 0.45}
trajectory: {goal: [0.03, 0.02, 0.1], duration: 3.0}
faults: []
