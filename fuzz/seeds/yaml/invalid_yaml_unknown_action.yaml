# expect: labrun::syntax::yaml_value
# `detekt` is not an action; the bare-word actions are `detect` and `home`.
protocol: minimal spin
tubes:
  - {name: sample, volume: 1 mL, at: rack.A1, color: red}
  - {name: balance, volume: 1 mL, at: rack.A2, color: clear}
steps:
  - step: spin
    do:
      - detekt
      - load: sample
        into: bucket 1
      - load: balance
        into: bucket 2
      - spin: 10000 rpm
        for: 30 s
      - unload: sample
      - unload: balance
