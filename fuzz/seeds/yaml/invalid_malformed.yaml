# expect: labrun::syntax::yaml
# The second tube's `volume:` is indented more than its `name:`, which is not valid YAML.
protocol: minimal spin
tubes:
  - name: sample
    volume: 1 mL
    at: rack.A1
  - name: balance
      volume: 1 mL
    at: rack.A2
steps:
  - step: spin
    do:
      - load: sample
        into: bucket 1
      - load: balance
        into: bucket 2
      - spin: 10000 rpm
        for: 30 s
      - unload: sample
      - unload: balance
