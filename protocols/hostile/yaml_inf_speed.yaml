# expect: labrun::syntax::number
# YAML's .inf as a spin speed.
protocol: minimal spin
tubes:
  - name: sample
    volume: 1 mL
    at: rack.A1
    color: red
  - name: balance
    volume: 1 mL
    at: rack.A2
    color: clear
steps:
  - step: spin
    do:
      - load: sample
        into: bucket 1
      - load: balance
        into: bucket 2
      - spin: .inf
        for: 30 s
      - unload: sample
      - unload: balance
