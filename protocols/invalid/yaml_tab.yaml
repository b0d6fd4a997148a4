# expect: labrun::syntax::yaml
# The first tube is indented with a tab, which YAML does not allow: it indents with spaces only.
protocol: minimal spin
tubes:
	- {name: sample, volume: 1 mL, at: rack.A1, color: red}
  - {name: balance, volume: 1 mL, at: rack.A2, color: clear}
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
