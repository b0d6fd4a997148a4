# expect: labrun::plan::too_large
# The YAML form at exactly 32 levels, each a repeat of 2: 2^30 waits.
protocol: deep
steps:
  - step: deep
    do:
      - repeat: 2
        do:
          - repeat: 2
            do:
              - repeat: 2
                do:
                  - repeat: 2
                    do:
                      - repeat: 2
                        do:
                          - repeat: 2
                            do:
                              - repeat: 2
                                do:
                                  - repeat: 2
                                    do:
                                      - repeat: 2
                                        do:
                                          - repeat: 2
                                            do:
                                              - repeat: 2
                                                do:
                                                  - repeat: 2
                                                    do:
                                                      - repeat: 2
                                                        do:
                                                          - repeat: 2
                                                            do:
                                                              - repeat: 2
                                                                do:
                                                                  - repeat: 2
                                                                    do:
                                                                      - repeat: 2
                                                                        do:
                                                                          - repeat: 2
                                                                            do:
                                                                              - repeat: 2
                                                                                do:
                                                                                  - repeat: 2
                                                                                    do:
                                                                                      - repeat: 2
                                                                                        do:
                                                                                          - repeat: 2
                                                                                            do:
                                                                                              - repeat: 2
                                                                                                do:
                                                                                                  - repeat: 2
                                                                                                    do:
                                                                                                      - repeat: 2
                                                                                                        do:
                                                                                                          - repeat: 2
                                                                                                            do:
                                                                                                              - repeat: 2
                                                                                                                do:
                                                                                                                  - repeat: 2
                                                                                                                    do:
                                                                                                                      - repeat: 2
                                                                                                                        do:
                                                                                                                          - repeat: 2
                                                                                                                            do:
                                                                                                                              - wait: 1 s
