# expect: labrun::syntax::number
# A constant holding YAML's .Inf.
protocol: settle
let:
  spin_time: .Inf
steps:
  - step: settle
    do:
      - wait: 1 s
