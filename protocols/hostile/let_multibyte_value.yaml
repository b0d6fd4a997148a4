# expect: labrun::syntax::yaml_value
# Found by fuzzing: a multi-byte value under a short `let` key once sliced a string inside a character.
protocol: p
let:
  a: ×
