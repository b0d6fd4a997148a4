# expect: labrun::plan::duration
# The spin time is a constant holding -90 s.
protocol: minimal spin
let:
  spin_time: -90 s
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
      - spin: 10000 rpm
        for: spin_time
      - unload: sample
      - unload: balance
