# expect: labrun::plan::volume
# A fill to -5 uL, right after its pause.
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
      - pause: Top up the sample.
      - fill: sample
        to: -5 uL
      - spin: 10000 rpm
        for: 30 s
      - unload: sample
      - unload: balance
