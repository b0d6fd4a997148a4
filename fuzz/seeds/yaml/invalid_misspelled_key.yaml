# expect: labrun::syntax::yaml_key
# The tube key `colr` is a misspelling of `color`.
protocol: minimal spin
machine: benchtop
tubes:
  - name: sample
    volume: 1 mL
    at: rack.A1
    color: red
  - name: balance
    volume: 1 mL
    at: rack.A2
    colr: clear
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
