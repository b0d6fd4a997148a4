# expect: labrun::syntax::yaml_value
# A repeat count of 1e6, which YAML reads as a float.
protocol: washes
steps:
  - repeat: 1e6
    steps:
      - step: wash
        do:
          - wait: 1 s
