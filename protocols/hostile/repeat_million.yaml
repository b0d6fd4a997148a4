# expect: labrun::plan::too_large
# A step repeated 10^6 times through a constant.
protocol: ticks
let:
  n: 1000000
steps:
  - repeat: n
    steps:
      - step: tick
        do:
          - wait: 1 s
