# expect: labrun::plan::speed
# A spin at 0 rpm.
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
      - spin: 0 rpm
        for: 30 s
      - unload: sample
      - unload: balance
