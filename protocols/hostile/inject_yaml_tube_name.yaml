# expect: labrun::syntax::parse
# A tube name holding `;M112`.
protocol: minimal spin
tubes:
  - name: "sample;M112"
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
      - load: "sample;M112"
        into: bucket 1
      - load: balance
        into: bucket 2
      - spin: 10000 rpm
        for: 30 s
      - unload: "sample;M112"
      - unload: balance
