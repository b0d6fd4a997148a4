# expect: labrun::syntax::parse
# The spin speed `6708` has no unit; YAML quantities use the language's own syntax (`6708 xg`).
protocol: clear a lysate
tubes:
  - {name: lysate, volume: 600 uL, at: rack.A1, color: orange}
  - {name: balance, volume: 600 uL, at: rack.A2, color: yellow}
steps:
  - step: clear
    do:
      - load: lysate
        into: bucket any
      - load: balance
        into: bucket opposite lysate
      - spin: 6708
        for: 2 min
      - unload: lysate
      - unload: balance
