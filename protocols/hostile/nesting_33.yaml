# expect: labrun::syntax::too_deep
# The YAML form: a step and 31 nested repeats, 33 levels.
protocol: deep
steps:
  - step: deep
    do:
      - repeat: 1
        do:
          - repeat: 1
            do:
              - repeat: 1
                do:
                  - repeat: 1
                    do:
                      - repeat: 1
                        do:
                          - repeat: 1
                            do:
                              - repeat: 1
                                do:
                                  - repeat: 1
                                    do:
                                      - repeat: 1
                                        do:
                                          - repeat: 1
                                            do:
                                              - repeat: 1
                                                do:
                                                  - repeat: 1
                                                    do:
                                                      - repeat: 1
                                                        do:
                                                          - repeat: 1
                                                            do:
                                                              - repeat: 1
                                                                do:
                                                                  - repeat: 1
                                                                    do:
                                                                      - repeat: 1
                                                                        do:
                                                                          - repeat: 1
                                                                            do:
                                                                              - repeat: 1
                                                                                do:
                                                                                  - repeat: 1
                                                                                    do:
                                                                                      - repeat: 1
                                                                                        do:
                                                                                          - repeat: 1
                                                                                            do:
                                                                                              - repeat: 1
                                                                                                do:
                                                                                                  - repeat: 1
                                                                                                    do:
                                                                                                      - repeat: 1
                                                                                                        do:
                                                                                                          - repeat: 1
                                                                                                            do:
                                                                                                              - repeat: 1
                                                                                                                do:
                                                                                                                  - repeat: 1
                                                                                                                    do:
                                                                                                                      - repeat: 1
                                                                                                                        do:
                                                                                                                          - repeat: 1
                                                                                                                            do:
                                                                                                                              - repeat: 1
                                                                                                                                do:
                                                                                                                                  - wait: 1 s
