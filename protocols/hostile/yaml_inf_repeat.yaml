# expect: labrun::syntax::number
# A repeat count of .inf.
protocol: washes
steps:
  - repeat: .inf
    steps:
      - step: wash
        do:
          - wait: 1 s
