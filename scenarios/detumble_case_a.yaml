# Case A of the paper's Table 4: the nominal detumble with a 180.0 kg / 198.0 kg m^2 target.
extends: detumble.yaml
name: detumble_case_a
description: dual-arm detumble, Table 4 case A (target 180.0 kg, 198.0 kg m^2)
dual_arm:
  target:
    mass_kg: 180.0
    inertia_kg_m2: 198.0
