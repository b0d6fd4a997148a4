# expect: labrun::syntax::yaml_value
# `tubes` must be a list of tubes, but here it is a single mapping.
protocol: minimal spin
machine: benchtop
tubes:
  name: sample
  volume: 1 mL
  at: rack.A1
steps:
  - step: spin
    do:
      - load: sample
        into: bucket 1
      - spin: 10000 rpm
        for: 30 s
      - unload: sample
