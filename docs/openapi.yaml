openapi: 3.0.3
info:
  title: labrun serve
  version: 0.1.0
  description: |
    The JSON API of `labrun serve`, which its own web page uses. One server owns one bench
    and runs queued protocols on it one at a time; every run writes the same run folder and
    journal as `labrun FILE`.

    Every change is a POST whose body is `application/json` (or `application/octet-stream`
    for a protocol file's own bytes), so a page on another site cannot send one without a
    CORS preflight, which this server never answers. Off loopback, every change also needs
    `Authorization: Bearer TOKEN`. Errors are JSON with the same diagnostic codes as the
    command line.
servers:
  - url: http://127.0.0.1:8080
components:
  securitySchemes:
    token:
      type: http
      scheme: bearer
  schemas:
    Error:
      type: object
      required: [error]
      properties:
        error:
          type: object
          required: [code, message]
          properties:
            code: { type: string, example: "labrun::plan::unknown_location" }
            message: { type: string }
            codes:
              type: array
              items: { type: string }
              description: every diagnostic's code, errors first (a refused protocol)
            diagnostics:
              type: string
              description: the diagnostics as `labrun check` prints them, without colour
    Current:
      type: object
      nullable: true
      properties:
        ticket: { type: integer }
        id: { type: string, description: "the run folder's name under runs/" }
        protocol: { type: string }
        steps: { type: integer }
        step: { type: integer, description: "the step under way, from 1; 0 before the first" }
        step_text: { type: string }
        line: { type: integer }
        lines: { type: integer }
        t: { type: number, description: machine time, seconds }
        estimate_s: { type: number }
        prompt: { type: string, nullable: true, description: the operator's request waiting }
        frames: { type: integer }
        stopping: { type: boolean }
  parameters:
    id:
      name: id
      in: path
      required: true
      schema: { type: string }
      description: a run folder's name, looked up among the runs that exist
paths:
  /api/bench:
    get:
      summary: The bench, the run under way, the queue, and runs that ended early
      responses:
        "200":
          description: the bench
          content:
            application/json:
              schema:
                type: object
                properties:
                  bench:
                    type: string
                    enum: [sim, port, duet]
                    description: the in-process simulator, a board over USB serial (--port), or a Duet over HTTP (--duet)
                  board:
                    type: string
                    nullable: true
                    description: the serial port or the Duet's URL; null on the simulator
                  camera:
                    type: string
                    nullable: true
                    description: a board's camera (sim, the served simulator's, or a video device); null on the simulator
                  machine: { type: string }
                  seed: { type: integer }
                  realtime: { type: boolean }
                  token_needed: { type: boolean }
                  current: { $ref: "#/components/schemas/Current" }
                  queued: { type: array, items: { type: object } }
                  done: { type: array, items: { type: object } }
                  watchers: { type: integer }
                  protocols: { type: array, items: { type: string } }
                  interrupted:
                    type: array
                    items: { type: string }
                    description: the newest 50 runs' ids that were cut off or stopped early, not under way nor queued for a resume

  /api/runs:
    get:
      summary: The run folders under runs/, newest first (at most 200)
      responses:
        "200":
          description: the runs
          content:
            application/json:
              schema:
                type: object
                properties:
                  runs:
                    type: array
                    items:
                      type: object
                      properties:
                        id: { type: string }
                        protocol: { type: string }
                        backend: { type: string }
                        steps: { type: integer }
                        records: { type: integer }
                        state: { type: string, enum: [running, finished, stopped, cut off] }
    post:
      summary: Queue a protocol, by name, by text, or as a file's bytes
      security: [{ token: [] }, {}]
      parameters:
        - name: name
          in: query
          schema: { type: string }
          description: with application/octet-stream, the file's name (its extension gives the format)
      requestBody:
        required: true
        content:
          application/json:
            schema:
              oneOf:
                - type: object
                  required: [protocol]
                  properties:
                    protocol: { type: string, description: "a file name in protocols/" }
                - type: object
                  required: [text]
                  properties:
                    text: { type: string }
                    format: { type: string, enum: [proto, yaml] }
                    name: { type: string }
          application/octet-stream:
            schema: { type: string, format: binary }
      responses:
        "202":
          description: queued
          content:
            application/json:
              schema:
                type: object
                properties:
                  ticket: { type: integer }
                  protocol: { type: string }
                  ahead: { type: integer }
        "400": { description: not the JSON this API takes, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "401": { description: the token is missing or wrong, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "404": { description: no such protocol, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "413": { description: larger than a protocol may be, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "415": { description: not a JSON or octet-stream body, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "422": { description: the protocol has errors, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/check:
    post:
      summary: What a protocol will do, without running it
      description: |
        The same bodies as POST /api/runs. Answers what `labrun check`, `plan` and `gcode`
        say: the plan with its added steps marked, the estimate, the G-code preview, and the
        timeline and toolpath pictures as SVG; or the diagnostics, as a 422.
      security: [{ token: [] }, {}]
      requestBody:
        required: true
        content:
          application/json:
            schema: { type: object }
          application/octet-stream:
            schema: { type: string, format: binary }
      responses:
        "200":
          description: the protocol checked
          content:
            application/json:
              schema:
                type: object
                properties:
                  protocol: { type: string }
                  warnings: { type: array, items: { type: string } }
                  diagnostics: { type: string }
                  plan: { type: string }
                  steps: { type: integer }
                  added: { type: integer }
                  estimate_s: { type: number, nullable: true }
                  gcode: { type: string }
                  timeline_svg: { type: string, nullable: true }
                  toolpath_svg: { type: string, nullable: true }
        "422": { description: the protocol has errors, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/deck.svg:
    get:
      summary: The deck as the run under way (or the last) believes it to be
      responses:
        "200":
          description: the deck view
          content:
            image/svg+xml:
              schema: { type: string }
  /api/runs/{id}:
    get:
      summary: A run's journal, record by record
      parameters: [{ $ref: "#/components/parameters/id" }]
      responses:
        "200":
          description: the run
          content:
            application/json:
              schema:
                type: object
                properties:
                  id: { type: string }
                  state: { type: string }
                  frames: { type: integer }
                  records: { type: array, items: { type: object } }
                  resume:
                    type: object
                    nullable: true
                    description: for a run that ended early and is not under way, what a resume would meet
                    properties:
                      moving:
                        type: object
                        nullable: true
                        description: the tube being moved when the run ended, and the two places it may be settled at
                        properties:
                          tube: { type: string }
                          from: { type: string }
                          to: { type: string }
                      refused:
                        type: object
                        nullable: true
                        description: what refuses a resume with nothing settled (labrun::resume::in_doubt until the operator says where `moving.tube` is)
                        properties:
                          code: { type: string }
                          message: { type: string }
        "404": { description: no such run, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/runs/{id}/resume:
    post:
      summary: Carry on a run that ended early, on a simulated bench rebuilt as its journal left it (as `labrun resume`)
      description: |
        Each tube the operator settles is checked as `labrun resume --tube TUBE=PLACE` checks
        it, and the journal records it (by "the web page (Resume)") when the resume starts.
        Nothing in the run folder changes when the request is refused.
      security: [{ token: [] }, {}]
      parameters: [{ $ref: "#/components/parameters/id" }]
      requestBody:
        content:
          application/json:
            schema:
              type: object
              properties:
                tubes:
                  type: object
                  additionalProperties: { type: string }
                  description: a tube in doubt and the place it is at (where it came from or where it was going, as `resume.moving` gives them)
      responses:
        "202": { description: the resume is queued }
        "400": { description: the body is not of this shape, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "404": { description: no such run, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "409": { description: "refused, with `labrun resume`'s code (labrun::resume::in_doubt, ::settle, ::finished, ...), or labrun::web::busy (under way or queued), labrun::web::resume_board (the run used a board)", content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/runs/{id}/stop:
    post:
      summary: Stop the run under way safely (as SIGINT does)
      security: [{ token: [] }, {}]
      parameters: [{ $ref: "#/components/parameters/id" }]
      requestBody:
        content:
          application/json:
            schema: { type: object }
      responses:
        "202": { description: stopping }
        "409": { description: that run is not under way, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/runs/{id}/operator:
    post:
      summary: Answer the operator's request that the run waits on (Continue)
      security: [{ token: [] }, {}]
      parameters: [{ $ref: "#/components/parameters/id" }]
      requestBody:
        content:
          application/json:
            schema: { type: object }
      responses:
        "202": { description: answered }
        "409": { description: no request waits in that run, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/runs/{id}/frames/{n}:
    get:
      summary: The n-th frame vision read in a run (from 0, in the journal's order), annotated
      parameters:
        - { $ref: "#/components/parameters/id" }
        - { name: n, in: path, required: true, schema: { type: integer, minimum: 0 } }
      responses:
        "200":
          description: the frame
          content:
            image/jpeg:
              schema: { type: string, format: binary }
        "404": { description: no such run or frame, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/runs/{id}/archive:
    get:
      summary: The run folder as one tar file (its journal, plan.json and frames; regular files only, no link followed)
      parameters: [{ $ref: "#/components/parameters/id" }]
      responses:
        "200":
          description: the archive, every file under the run's id
          content:
            application/x-tar:
              schema: { type: string, format: binary }
        "404": { description: no such run, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/events:
    get:
      summary: Server-Sent Events, live
      description: |
        `hello` (the bench, as /api/bench), then for each run: `started`, `step`, `line`,
        `frame`, `prompt`, `answered`, `done` (a step finished, with the ledger), `stopping`,
        `stopped`, `finished`, `ended` (how it ended, the labrun code it stopped with, and the
        final ledger); `paused` and `resumed` (held between steps, from the SiLA 2 server's
        PauseController); `refused` when a queued run cannot start or is cancelled before it
        starts. A client that falls behind by 1024 events is dropped.
      responses:
        "200":
          description: the event stream
          content:
            text/event-stream:
              schema: { type: string }
