# expect: labrun::plan::too_large
# Two nested repeats of 1000 inside a step: 10^6 waits.
protocol: ticks
steps:
  - step: tick
    do:
      - repeat: 1000
        do:
          - repeat: 1000
            do:
              - wait: 1 s
