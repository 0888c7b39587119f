# Case C of the paper's Table 4: the nominal detumble with a 120.0 kg / 132.0 kg m^2 target.
extends: detumble.yaml
name: detumble_case_c
description: dual-arm detumble, Table 4 case C (target 120.0 kg, 132.0 kg m^2)
dual_arm:
  target:
    mass_kg: 120.0
    inertia_kg_m2: 132.0
