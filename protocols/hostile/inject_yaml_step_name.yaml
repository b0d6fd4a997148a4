# expect: labrun::syntax::control
# A step name with a carriage return and G28.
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
  - step: "spin\rG28"
    do:
      - load: sample
        into: bucket 1
      - load: balance
        into: bucket 2
      - spin: 10000 rpm
        for: 30 s
      - unload: sample
      - unload: balance
