# expect: labrun::syntax::number
# YAML's -.inf as a wait.
protocol: settle
steps:
  - step: settle
    do:
      - wait: -.inf
