# Case D of the paper's Table 4: the nominal detumble with a 80.0 kg / 88.0 kg m^2 target.
extends: detumble.yaml
name: detumble_case_d
description: dual-arm detumble, Table 4 case D (target 80.0 kg, 88.0 kg m^2)
dual_arm:
  target:
    mass_kg: 80.0
    inertia_kg_m2: 88.0
