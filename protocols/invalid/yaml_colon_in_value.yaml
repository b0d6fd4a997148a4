# expect: labrun::syntax::yaml
# The pause message holds `: ` and is not quoted, so YAML reads `Note` as a key.
protocol: minimal spin
tubes:
  - {name: sample, volume: 1 mL, at: rack.A1, color: red}
  - {name: balance, volume: 1 mL, at: rack.A2, color: clear}
steps:
  - step: spin
    do:
      - load: sample
        into: bucket 1
      - load: balance
        into: bucket 2
      - spin: 10000 rpm
        for: 30 s
      - pause: Note: keep the sample on ice
      - unload: sample
      - unload: balance
