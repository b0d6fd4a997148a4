# expect: labrun::syntax::control
# A pause message as a YAML block scalar: its lines hold M112.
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
      - pause: |
          Close the lid.
          M112
      - spin: 10000 rpm
        for: 30 s
      - unload: sample
      - unload: balance
