# expect: labrun::syntax::number
# A volume of 1e309 uL in a quantity string.
protocol: minimal spin
tubes:
  - name: sample
    volume: "1e309 uL"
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
      - spin: 10000 rpm
        for: 30 s
      - unload: sample
      - unload: balance
