# expect: labrun::plan::unbalanced
# The YAML form is checked like the language: 1.5 mL against 1 mL in opposite buckets is unbalanced.
protocol: clear a lysate
machine: benchtop
tubes:
  - {name: lysate, volume: 1.5 mL, at: rack.A1, color: orange}
  - {name: balance, volume: 1 mL, at: rack.A2, color: yellow}
steps:
  - step: clear
    do:
      - load: lysate
        into: bucket any
      - load: balance
        into: bucket opposite lysate
      - spin: 6708 xg
        for: 2 min
      - unload: lysate
      - unload: balance
