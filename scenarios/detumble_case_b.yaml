# Case B of the paper's Table 4: the nominal detumble with a 160.0 kg / 176.0 kg m^2 target.
extends: detumble.yaml
name: detumble_case_b
description: dual-arm detumble, Table 4 case B (target 160.0 kg, 176.0 kg m^2)
dual_arm:
  target:
    mass_kg: 160.0
    inertia_kg_m2: 176.0
