# The YAML twin of dna_extraction.proto: the same protocol, and the same plan.
protocol: DNA extraction, spin column
machine: benchtop

let:
  full_speed: 6708 xg
  clear_time: 2 min
  bind_time: 1 min
  wash_time: 1 min
  final_wash: 3 min
  dry_time: 2 min
  elute_time: 1 min

tubes:
  - name: lysate
    volume: 600 uL
    at: rack.A1
    color: orange
  - name: balance
    volume: 600 uL
    at: rack.A2
    color: yellow
  - name: column
    volume: 0 uL
    color: purple

steps:
  - step: clear the lysate
    do:
      - load: lysate
        into: bucket any
      - load: balance
        into: bucket opposite lysate
      - spin: full_speed
        for: clear_time
      - unload: lysate
        to: rack.A1
      - unload: balance
        to: rack.A2

  - step: bind
    do:
      - pause: "Mix the cleared supernatant with 600 uL binding buffer. Load 600 uL onto a spin column, put it in rack.B1, and set the balance to 600 uL."
      - place: column
        at: rack.B1
      - fill: column
        to: 600 uL
      - load: column
        into: bucket any
      - load: balance
        into: bucket opposite column
      - spin: full_speed
        for: bind_time
      - unload: column
      - unload: balance

  - step: bind the rest
    do:
      - pause: "Discard the flow-through. Load the remaining 600 uL of the mix onto the column."
      - fill: column
        to: 600 uL
      - load: column
        into: bucket any
      - load: balance
        into: bucket opposite column
      - spin: full_speed
        for: bind_time
      - unload: column
      - unload: balance

  - step: wash 1
    do:
      - pause: "Discard the flow-through. Add 500 uL wash buffer 1 to the column. Set the balance to 500 uL."
      - fill: column
        to: 500 uL
      - fill: balance
        to: 500 uL
      - load: column
        into: bucket any
      - load: balance
        into: bucket opposite column
      - spin: full_speed
        for: wash_time
      - unload: column
      - unload: balance

  - step: wash 2
    do:
      - pause: "Discard the flow-through. Add 500 uL wash buffer 2 to the column."
      - fill: column
        to: 500 uL
      - load: column
        into: bucket any
      - load: balance
        into: bucket opposite column
      - spin: full_speed
        for: final_wash
      - unload: column
      - unload: balance

  - step: dry the membrane
    do:
      - pause: "Discard the flow-through and put the column back in its collection tube. Empty the balance tube."
      - fill: column
        to: 0 uL
      - fill: balance
        to: 0 uL
      - load: column
        into: bucket any
      - load: balance
        into: bucket opposite column
      - spin: full_speed
        for: dry_time
      - unload: column
      - unload: balance

  - step: elute
    do:
      - pause: "Move the column into a fresh 1.5 mL tube. Add 100 uL elution buffer to the membrane. Put 100 uL water in the balance."
      - fill: column
        to: 100 uL
      - fill: balance
        to: 100 uL
      - load: column
        into: bucket any
      - load: balance
        into: bucket opposite column
      - wait: 1 min
      - spin: full_speed
        for: elute_time
      - unload: column
      - unload: balance

  - step: finish
    do:
      - pause: "Discard the column. The DNA is in the tube in rack.B1: cap it and store it at -20 C."
