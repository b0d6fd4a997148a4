# The YAML twin of repeat_wash.proto.
protocol: pellet wash, three times
machine: benchtop
let:
  washes: 3
  spin_time: 90 s
tubes:
  - {name: cells, volume: 1.2 mL, at: rack.A1, color: pink}
  - {name: balance, volume: 1.2 mL, at: rack.A2, color: blue}
steps:
  - repeat: washes
    steps:
      - step: wash
        do:
          - load: cells
            into: bucket any
          - load: balance
            into: bucket opposite cells
          - spin: 6708 xg
            for: spin_time
          - unload: cells
          - unload: balance
          - pause: Pour off the supernatant from cells and resuspend the pellet in 1.2 mL buffer.
  - step: settle
    do:
      - repeat: 2
        do:
          - wait: 30 s
          - detect
