# Case E of the paper's Table 4: the nominal detumble with a 20.0 kg / 22.0 kg m^2 target.
extends: detumble.yaml
name: detumble_case_e
description: dual-arm detumble, Table 4 case E (target 20.0 kg, 22.0 kg m^2)
dual_arm:
  target:
    mass_kg: 20.0
    inertia_kg_m2: 22.0
