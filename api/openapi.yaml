openapi: 3.1.0
info:
  title: shearlab
  description: 'Rheology of dense suspensions under shear rotation: jobs, series, live streams, experiment uploads and comparisons. A shared server (`serve --auth token`) needs a lab''s bearer token on every route but /healthz and this document; a single-user server (`--auth none`, loopback only) needs none.'
  license:
    name: ''
  version: 0.1.0
paths:
  /api/v1/compare:
    get:
      tags:
      - experiments
      summary: Compare the sources of one protocol (φ, θ) on one strain axis.
      operationId: compare
      parameters:
      - name: phi
        in: query
        required: true
        schema:
          type: number
          format: double
      - name: theta_deg
        in: query
        required: true
        schema:
          type: number
          format: double
      - name: experiment
        in: query
        description: 'Experiment job id (default: the newest with data at phi, theta)'
        required: false
        schema:
          type: string
      - name: dem
        in: query
        description: DEM job id
        required: false
        schema:
          type: string
      - name: gw
        in: query
        description: 'GW job id (or a fit job''s: the model at its fitted parameters)'
        required: false
        schema:
          type: string
      - name: format
        in: query
        description: json (default) or csv (header and units rows)
        required: false
        schema:
          type: string
          enum:
          - json
          - csv
      - name: max_points
        in: query
        description: At most this many rows (for display)
        required: false
        schema:
          type: integer
          format: int64
          minimum: 2
      responses:
        '200':
          description: 'The sources on one strain axis (`format=csv`: the same rows as CSV with header and units rows)'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CompareView'
            text/csv:
              schema:
                type: string
        '400':
          description: A missing or bad parameter (phi, theta_deg, format, …)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: No source at this phi and theta
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: The sources together have more points at theta_deg than one response may read (--max-response-points); `errors[0].field` names the source with the most (experiment, dem or gw)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/estimate:
    post:
      tags:
      - jobs
      summary: Estimate a job's cost without creating it.
      operationId: estimate_job
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JobSpec'
            examples:
              dem:
                summary: 'Particle simulation: 50 particles, a reversal and a continued shear'
                value:
                  dem:
                    checkpoint_every_strain: 1
                    contact_damping:
                      relaxation_time: 0.001
                    kn: 10000
                    kt: 5000
                    lubrication: full
                    max_displacement: 0.001
                    max_replicas: 16
                    mu: 0.5
                    n: 50
                    output_every_strain: 0.01
                    replicas: 1
                    seed: 1
                    size_ratio: 1.4
                  kind: dem
                  label: small reversal
                  phi: 0.5
                  protocol:
                    preshear:
                      strain: 1
                    rate: 1
                    strain: 0.5
                    theta_deg:
                    - 0
                    - 180
                  tags:
                  - example
              dem_auto:
                summary: Particle simulation grown from 50 particles until the finite-size shift meets the tolerance
                value:
                  dem:
                    kn: auto
                    kt: auto
                    max_n: 100
                    max_replicas: 2
                    n: auto
                    n_start: 50
                  kind: dem
                  phi: 0.5
                  protocol:
                    preshear:
                      strain: 1
                    strain: 0.5
                    theta_deg: 180
                  tolerance: 0.05
              experiment:
                summary: A cross rheometer experiment awaiting its files
                value:
                  date: 2026-12-24
                  instrument:
                    first_usable_strain: 0.05
                    gap_m: 0.001
                    plate_area_m2: 0.0004
                    stroke_m: 0.05
                  kind: experiment
                  label: cornstarch φ = 0.45
                  notes: example
                  operator: A. Lab
                  phi: 0.45
                  protocol:
                    preshear:
                      strain: 5
                    rate: 1
                    strain: 5
                    theta_deg:
                    - 90
                  sample:
                    eta0_pa_s: 0.1
                    fluid: glycerol
                    particle_diameter_m: 0.00001
                    temperature_c: 20
                  tags:
                  - example
              fit:
                summary: 'GW parameters fitted to a job (the target: one of the lab''s experiments or DEM jobs)'
                value:
                  fit:
                    parameters:
                      beta:
                        max: 50
                        min: 0.5
                        start: 7
                    target: 00000000-0000-0000-0000-000000000000
                  kind: fit
              gw_program:
                summary: 'GW model along a flow program: shear, a turn, force control, a general flow'
                value:
                  kind: gw
                  output:
                    points: 10
                  phi: 0.45
                  protocol:
                    preshear: steady
                    programs:
                    - label: four segments
                      segments:
                      - shear:
                          direction_deg: 0
                          strain: 1
                      - turn:
                          from_deg: 0
                          strain: 1
                          to_deg: 90
                      - force:
                          direction_deg: 90
                          strain: 1
                      - flow:
                          strain: 1
                          velocity_gradient:
                          - - 0
                            - 1
                            - 0
                          - - 0
                            - 0
                            - 0
                          - - 0
                            - 0
                            - 0
              gw_strains:
                summary: GW model at listed strains after a reversal
                value:
                  kind: gw
                  output:
                    strains:
                    - 0
                    - 0.1
                    - 0.5
                    - 2
                  phi: 0.45
                  protocol:
                    strain: 2
                    theta_deg: 180
              gw_sweep:
                summary: 'GW model: three rotation angles after a finite preshear, a log grid'
                value:
                  gw:
                    alpha0: 2.4
                    beta: 7
                    chi0: 2.3
                    method: adaptive
                    phi_j: 0.58
                    phi_rcp: 0.65
                  kind: gw
                  label: sweep at φ = 0.45
                  output:
                    first_strain: 0.001
                    points: 20
                    spacing: log
                  phi: 0.45
                  protocol:
                    preshear:
                      strain: 5
                    strain: 2
                    theta_deg:
                    - 0
                    - 90
                    - 180
                  tags:
                  - example
                  tolerance: 1e-9
        required: true
      responses:
        '200':
          description: 'The estimate (`refused` lists the limits it passes: submitting it would answer 422)'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/EstimateView'
        '400':
          description: Malformed JSON
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Body too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: The job breaks a rule; `errors` names the fields
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/events:
    get:
      tags:
      - streams
      summary: 'Status changes of the lab''s jobs, as server-sent events (`event: job`, data a JobEvent).'
      operationId: events
      responses:
        '200':
          description: text/event-stream of JobEvent
          content:
            text/event-stream:
              schema:
                $ref: '#/components/schemas/JobEvent'
        '400':
          description: A query parameter (the route takes none)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: Too many streams open for the token or the lab
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs:
    get:
      tags:
      - jobs
      summary: List jobs, newest first, with cursor pagination.
      operationId: list_jobs
      parameters:
      - name: kind
        in: query
        description: Only jobs of this kind.
        required: false
        schema:
          type: string
          enum:
          - gw
          - dem
          - experiment
          - fit
      - name: status
        in: query
        description: Only jobs in this status.
        required: false
        schema:
          type: string
          enum:
          - queued
          - running
          - cancel_requested
          - succeeded
          - failed
          - cancelled
          - awaiting_data
      - name: phi
        in: query
        description: Only jobs at this volume fraction.
        required: false
        schema:
          type: number
          format: double
      - name: tag
        in: query
        description: Only jobs with this tag.
        required: false
        schema:
          type: string
      - name: limit
        in: query
        description: Jobs per page (default 50).
        required: false
        schema:
          type: integer
          format: int64
          maximum: 500
          minimum: 1
      - name: cursor
        in: query
        description: '`next_cursor` of the previous page (opaque: the last job of that page).'
        required: false
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobList'
          links:
            cancel_job:
              operationId: cancel_job
              parameters:
                id: $response.body#/jobs/0/id
            delete_job:
              operationId: delete_job
              parameters:
                id: $response.body#/jobs/0/id
            get_figure:
              operationId: get_figure
              parameters:
                id: $response.body#/jobs/0/id
                name: eta12.svg
            get_job:
              operationId: get_job
              parameters:
                id: $response.body#/jobs/0/id
            get_polar:
              operationId: get_polar
              parameters:
                id: $response.body#/jobs/0/id
            get_preshear:
              operationId: get_preshear
              parameters:
                id: $response.body#/jobs/0/id
            get_provenance:
              operationId: get_provenance
              parameters:
                id: $response.body#/jobs/0/id
            get_series:
              operationId: get_series
              parameters:
                id: $response.body#/jobs/0/id
            get_summary:
              operationId: get_summary
              parameters:
                id: $response.body#/jobs/0/id
            get_trajectory:
              operationId: get_trajectory
              parameters:
                id: $response.body#/jobs/0/id
            list_data:
              operationId: list_data
              parameters:
                id: $response.body#/jobs/0/id
            preview_data:
              operationId: preview_data
              parameters:
                id: $response.body#/jobs/0/id
            stream_job:
              operationId: stream_job
              parameters:
                id: $response.body#/jobs/0/id
            upload_data:
              operationId: upload_data
              parameters:
                id: $response.body#/jobs/0/id
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
    post:
      tags:
      - jobs
      summary: Submit a job.
      operationId: create_job
      parameters:
      - name: dedup
        in: query
        description: 'Default true: a model or simulation job identical to one of the lab''s (same content hash, not failed or cancelled) is not run again, the existing job is returned (200). false: always create. Experiments are never deduplicated (a repeat is a new measurement).'
        required: false
        schema:
          type: boolean
      - name: Idempotency-Key
        in: header
        description: A retry with the same key returns the first response and creates nothing
        required: false
        schema:
          type:
          - string
          - 'null'
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/JobSpec'
            examples:
              dem:
                summary: 'Particle simulation: 50 particles, a reversal and a continued shear'
                value:
                  dem:
                    checkpoint_every_strain: 1
                    contact_damping:
                      relaxation_time: 0.001
                    kn: 10000
                    kt: 5000
                    lubrication: full
                    max_displacement: 0.001
                    max_replicas: 16
                    mu: 0.5
                    n: 50
                    output_every_strain: 0.01
                    replicas: 1
                    seed: 1
                    size_ratio: 1.4
                  kind: dem
                  label: small reversal
                  phi: 0.5
                  protocol:
                    preshear:
                      strain: 1
                    rate: 1
                    strain: 0.5
                    theta_deg:
                    - 0
                    - 180
                  tags:
                  - example
              dem_auto:
                summary: Particle simulation grown from 50 particles until the finite-size shift meets the tolerance
                value:
                  dem:
                    kn: auto
                    kt: auto
                    max_n: 100
                    max_replicas: 2
                    n: auto
                    n_start: 50
                  kind: dem
                  phi: 0.5
                  protocol:
                    preshear:
                      strain: 1
                    strain: 0.5
                    theta_deg: 180
                  tolerance: 0.05
              experiment:
                summary: A cross rheometer experiment awaiting its files
                value:
                  date: 2026-12-24
                  instrument:
                    first_usable_strain: 0.05
                    gap_m: 0.001
                    plate_area_m2: 0.0004
                    stroke_m: 0.05
                  kind: experiment
                  label: cornstarch φ = 0.45
                  notes: example
                  operator: A. Lab
                  phi: 0.45
                  protocol:
                    preshear:
                      strain: 5
                    rate: 1
                    strain: 5
                    theta_deg:
                    - 90
                  sample:
                    eta0_pa_s: 0.1
                    fluid: glycerol
                    particle_diameter_m: 0.00001
                    temperature_c: 20
                  tags:
                  - example
              fit:
                summary: 'GW parameters fitted to a job (the target: one of the lab''s experiments or DEM jobs)'
                value:
                  fit:
                    parameters:
                      beta:
                        max: 50
                        min: 0.5
                        start: 7
                    target: 00000000-0000-0000-0000-000000000000
                  kind: fit
              gw_program:
                summary: 'GW model along a flow program: shear, a turn, force control, a general flow'
                value:
                  kind: gw
                  output:
                    points: 10
                  phi: 0.45
                  protocol:
                    preshear: steady
                    programs:
                    - label: four segments
                      segments:
                      - shear:
                          direction_deg: 0
                          strain: 1
                      - turn:
                          from_deg: 0
                          strain: 1
                          to_deg: 90
                      - force:
                          direction_deg: 90
                          strain: 1
                      - flow:
                          strain: 1
                          velocity_gradient:
                          - - 0
                            - 1
                            - 0
                          - - 0
                            - 0
                            - 0
                          - - 0
                            - 0
                            - 0
              gw_strains:
                summary: GW model at listed strains after a reversal
                value:
                  kind: gw
                  output:
                    strains:
                    - 0
                    - 0.1
                    - 0.5
                    - 2
                  phi: 0.45
                  protocol:
                    strain: 2
                    theta_deg: 180
              gw_sweep:
                summary: 'GW model: three rotation angles after a finite preshear, a log grid'
                value:
                  gw:
                    alpha0: 2.4
                    beta: 7
                    chi0: 2.3
                    method: adaptive
                    phi_j: 0.58
                    phi_rcp: 0.65
                  kind: gw
                  label: sweep at φ = 0.45
                  output:
                    first_strain: 0.001
                    points: 20
                    spacing: log
                  phi: 0.45
                  protocol:
                    preshear:
                      strain: 5
                    strain: 2
                    theta_deg:
                    - 0
                    - 90
                    - 180
                  tags:
                  - example
                  tolerance: 1e-9
        required: true
      responses:
        '200':
          description: An identical job of the lab exists (dedup)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
          links:
            cancel_job:
              operationId: cancel_job
              parameters:
                id: $response.body#/id
            delete_job:
              operationId: delete_job
              parameters:
                id: $response.body#/id
            get_figure:
              operationId: get_figure
              parameters:
                id: $response.body#/id
                name: eta12.svg
            get_job:
              operationId: get_job
              parameters:
                id: $response.body#/id
            get_polar:
              operationId: get_polar
              parameters:
                id: $response.body#/id
            get_preshear:
              operationId: get_preshear
              parameters:
                id: $response.body#/id
            get_provenance:
              operationId: get_provenance
              parameters:
                id: $response.body#/id
            get_series:
              operationId: get_series
              parameters:
                id: $response.body#/id
            get_summary:
              operationId: get_summary
              parameters:
                id: $response.body#/id
            get_trajectory:
              operationId: get_trajectory
              parameters:
                id: $response.body#/id
            list_data:
              operationId: list_data
              parameters:
                id: $response.body#/id
            preview_data:
              operationId: preview_data
              parameters:
                id: $response.body#/id
            stream_job:
              operationId: stream_job
              parameters:
                id: $response.body#/id
            upload_data:
              operationId: upload_data
              parameters:
                id: $response.body#/id
        '201':
          description: Created (stored before this answer)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
          links:
            cancel_job:
              operationId: cancel_job
              parameters:
                id: $response.body#/id
            delete_job:
              operationId: delete_job
              parameters:
                id: $response.body#/id
            get_figure:
              operationId: get_figure
              parameters:
                id: $response.body#/id
                name: eta12.svg
            get_job:
              operationId: get_job
              parameters:
                id: $response.body#/id
            get_polar:
              operationId: get_polar
              parameters:
                id: $response.body#/id
            get_preshear:
              operationId: get_preshear
              parameters:
                id: $response.body#/id
            get_provenance:
              operationId: get_provenance
              parameters:
                id: $response.body#/id
            get_series:
              operationId: get_series
              parameters:
                id: $response.body#/id
            get_summary:
              operationId: get_summary
              parameters:
                id: $response.body#/id
            get_trajectory:
              operationId: get_trajectory
              parameters:
                id: $response.body#/id
            list_data:
              operationId: list_data
              parameters:
                id: $response.body#/id
            preview_data:
              operationId: preview_data
              parameters:
                id: $response.body#/id
            stream_job:
              operationId: stream_job
              parameters:
                id: $response.body#/id
            upload_data:
              operationId: upload_data
              parameters:
                id: $response.body#/id
        '400':
          description: Malformed JSON or parameter
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Idempotency key reused for another job
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Body too large
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: The job breaks a rule; `errors` names the fields
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '507':
          description: The lab's storage quota would be passed; `errors` names it
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/jobs/{id}:
    get:
      tags:
      - jobs
      summary: 'One job: status, progress, ETA, timings, errors.'
      operationId: get_job
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
    delete:
      tags:
      - jobs
      summary: |-
        Delete a finished job (or one whose cancel was asked: a job stuck on a full store) and
        its series.
      operationId: delete_job
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '204':
          description: Deleted
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Queued or running and not cancelled
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/jobs/{id}/cancel:
    post:
      tags:
      - jobs
      summary: 'Cancel: a queued job at once, a running one within one output batch.'
      operationId: cancel_job
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '202':
          description: Accepted
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Already finished
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/jobs/{id}/data:
    get:
      tags:
      - experiments
      summary: The uploads of an experiment, with their provenance.
      operationId: list_data
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/UploadList'
          links:
            get_upload:
              operationId: get_upload
              parameters:
                id: $request.path.id
                upload_id: $response.body#/uploads/0/id
            get_upload_file:
              operationId: get_upload_file
              parameters:
                id: $request.path.id
                upload_id: $response.body#/uploads/0/id
            get_upload_series:
              operationId: get_upload_series
              parameters:
                id: $request.path.id
                upload_id: $response.body#/uploads/0/id
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Not an experiment
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
    post:
      tags:
      - experiments
      summary: |-
        Upload one rheometer file (one angle, or several with a `theta_deg` column, per-block
        metadata or a list of angles): multipart (`file` field, the parameters as text fields) or
        the raw file as the body. All or nothing: a rejected file leaves no trace.
      operationId: upload_data
      parameters:
      - name: theta_deg
        in: query
        description: Angle of the file, or one per block (`90,180`); else a theta_deg column, block metadata, or the job's only angle
        required: false
        schema:
          type: string
          pattern: ^\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*(,\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*)*$
      - name: program
        in: query
        description: 'A program job''s file: the index of its program in protocol.programs (from 0; default the job''s only program)'
        required: false
        schema:
          type: integer
          format: int64
          minimum: 0
      - name: rotation_at_s
        in: query
        description: Time of the rotation on the file's clock, s (default 0; with a preshear block and a rotation block, on the rotation block's clock); earlier rows are the preshear
        required: false
        schema:
          type: number
          format: double
      - name: preshear_block
        in: query
        description: 'A rotational rheometer''s file: the block (1-based, as the preview numbers them) that is the preshear; default: the constant-rate block before the first one that reverses (θ = 180) or continues (θ = 0) its rate'
        required: false
        schema:
          type: integer
          format: int64
          minimum: 1
      - name: rotation_block
        in: query
        description: 'A rotational rheometer''s file: the block that is the rotation (default: the block after the preshear block)'
        required: false
        schema:
          type: integer
          format: int64
          minimum: 1
      - name: eta12_ss_pa_s
        in: query
        description: Steady preshear viscosity, Pa·s, when the file has no preshear rows
        required: false
        schema:
          type: number
          format: double
      - name: decimal
        in: query
        description: 'auto (default: detected, ambiguity is an error), point or comma'
        required: false
        schema:
          type: string
          enum:
          - auto
          - point
          - comma
      - name: columns
        in: query
        description: 'Explicit mapping, wins over the job''s instrument_profile and the aliases: `F_parallel:Force parallel,F_perp:Kraft 2 [mN]` (channels time, F_parallel, F_perp, Fx, Fz, x, z, theta_deg, index; for a rotational rheometer shear_stress, shear_rate, viscosity, strain, torque, deflection_angle; an optional [unit] for files without one)'
        required: false
        schema:
          type: string
      - name: force_axes
        in: query
        description: 'For Fx/Fz columns: flow (the sensor turns with the flow) or stage (x along the preshear direction, z along its vorticity)'
        required: false
        schema:
          type: string
          enum:
          - flow
          - stage
      - name: encoding
        in: query
        description: 'The file''s encoding when its bytes do not tell: utf-8, utf-16le, utf-16be, windows-1252, latin-1 (default: a byte-order mark, else UTF-8, else Windows-1252 for 8-bit text)'
        required: false
        schema:
          type: string
          enum:
          - utf-8
          - utf8
          - utf-16le
          - utf-16-le
          - utf16le
          - utf-16be
          - utf-16-be
          - utf16be
          - windows-1252
          - cp1252
          - windows1252
          - latin-1
          - latin1
          - iso-8859-1
      - name: file_name
        in: query
        description: Name recorded for a raw-body upload
        required: false
        schema:
          type: string
      - name: id
        in: path
        required: true
        schema:
          type: string
      requestBody:
        description: CSV with a units row or units in the header cells, a tab-separated instrument export (label column, intervals, `[step]` sections; UTF-8 or UTF-16 with BOM), or the JSON export form
        content:
          text/csv:
            schema:
              type: string
            examples:
              cross:
                summary: 'a cross rheometer file: time and two forces'
                value: |
                  time,F_parallel,F_perp
                  s,N,N
                  -5,0.000000,0.000000
                  -4.75,0.000221,0.000022
                  -4.5,0.000393,0.000039
                  -4.25,0.000528,0.000053
                  -4,0.000632,0.000063
                  -3.75,0.000713,0.000071
                  -3.5,0.000777,0.000078
                  -3.25,0.000826,0.000083
                  -3,0.000865,0.000086
                  -2.75,0.000895,0.000089
                  -2.5,0.000918,0.000092
                  -2.25,0.000936,0.000094
                  -2,0.000950,0.000095
                  -1.75,0.000961,0.000096
                  -1.5,0.000970,0.000097
                  -1.25,0.000976,0.000098
                  -1,0.000982,0.000098
                  -0.75,0.000986,0.000099
                  -0.5,0.000989,0.000099
                  -0.25,0.000991,0.000099
                  0,0.000600,0.000060
                  0.25,0.000688,0.000069
                  0.5,0.000757,0.000076
                  0.75,0.000811,0.000081
                  1,0.000853,0.000085
                  1.25,0.000885,0.000089
                  1.5,0.000911,0.000091
                  1.75,0.000930,0.000093
                  2,0.000946,0.000095
                  2.25,0.000958,0.000096
                  2.5,0.000967,0.000097
                  2.75,0.000974,0.000097
                  3,0.000980,0.000098
                  3.25,0.000984,0.000098
                  3.5,0.000988,0.000099
                  3.75,0.000991,0.000099
                  4,0.000993,0.000099
                  4.25,0.000994,0.000099
                  4.5,0.000996,0.000100
                  4.75,0.000997,0.000100
                  5,0.000997,0.000100
        required: true
      responses:
        '201':
          description: Stored and analysed
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/UploadView'
          links:
            get_upload:
              operationId: get_upload
              parameters:
                id: $request.path.id
                upload_id: $response.body#/upload/id
            get_upload_file:
              operationId: get_upload_file
              parameters:
                id: $request.path.id
                upload_id: $response.body#/upload/id
            get_upload_series:
              operationId: get_upload_series
              parameters:
                id: $request.path.id
                upload_id: $response.body#/upload/id
        '400':
          description: Bad parameter
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Not an experiment, no longer awaiting data, or an angle already uploaded
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: File over the size or row limit
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Rejected file: `errors` lists every problem found (up to 50), each with its line, column and field'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/jobs/{id}/data/preview:
    post:
      tags:
      - experiments
      summary: |-
        Read a file as an upload would, and store nothing: how it was read (encoding, format,
        decimal separator, blocks, each column with its unit and the channel it was taken for),
        its first rows as written and as numbers, what the conversion derives per angle, every
        choice made, and every problem (the same the upload would answer with). The same body
        and parameters as the upload; 200 whether or not the file would be accepted.
      operationId: preview_data
      parameters:
      - name: theta_deg
        in: query
        description: Angle of the file, or one per block (`90,180`); else a theta_deg column, block metadata, or the job's only angle
        required: false
        schema:
          type: string
          pattern: ^\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*(,\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*)*$
      - name: program
        in: query
        description: 'A program job''s file: the index of its program in protocol.programs (from 0; default the job''s only program)'
        required: false
        schema:
          type: integer
          format: int64
          minimum: 0
      - name: rotation_at_s
        in: query
        description: Time of the rotation on the file's clock, s (default 0; with a preshear block and a rotation block, on the rotation block's clock); earlier rows are the preshear
        required: false
        schema:
          type: number
          format: double
      - name: preshear_block
        in: query
        description: 'A rotational rheometer''s file: the block (1-based, as the preview numbers them) that is the preshear; default: the constant-rate block before the first one that reverses (θ = 180) or continues (θ = 0) its rate'
        required: false
        schema:
          type: integer
          format: int64
          minimum: 1
      - name: rotation_block
        in: query
        description: 'A rotational rheometer''s file: the block that is the rotation (default: the block after the preshear block)'
        required: false
        schema:
          type: integer
          format: int64
          minimum: 1
      - name: eta12_ss_pa_s
        in: query
        description: Steady preshear viscosity, Pa·s, when the file has no preshear rows
        required: false
        schema:
          type: number
          format: double
      - name: decimal
        in: query
        description: 'auto (default: detected, ambiguity is an error), point or comma'
        required: false
        schema:
          type: string
          enum:
          - auto
          - point
          - comma
      - name: columns
        in: query
        description: 'Explicit mapping, wins over the job''s instrument_profile and the aliases: `F_parallel:Force parallel,F_perp:Kraft 2 [mN]` (channels time, F_parallel, F_perp, Fx, Fz, x, z, theta_deg, index; for a rotational rheometer shear_stress, shear_rate, viscosity, strain, torque, deflection_angle; an optional [unit] for files without one)'
        required: false
        schema:
          type: string
      - name: force_axes
        in: query
        description: 'For Fx/Fz columns: flow (the sensor turns with the flow) or stage (x along the preshear direction, z along its vorticity)'
        required: false
        schema:
          type: string
          enum:
          - flow
          - stage
      - name: encoding
        in: query
        description: 'The file''s encoding when its bytes do not tell: utf-8, utf-16le, utf-16be, windows-1252, latin-1 (default: a byte-order mark, else UTF-8, else Windows-1252 for 8-bit text)'
        required: false
        schema:
          type: string
          enum:
          - utf-8
          - utf8
          - utf-16le
          - utf-16-le
          - utf16le
          - utf-16be
          - utf-16-be
          - utf16be
          - windows-1252
          - cp1252
          - windows1252
          - latin-1
          - latin1
          - iso-8859-1
      - name: file_name
        in: query
        description: Name recorded for a raw-body upload
        required: false
        schema:
          type: string
      - name: id
        in: path
        required: true
        schema:
          type: string
      requestBody:
        description: The file, as for the upload
        content:
          text/csv:
            schema:
              type:
              - string
              - 'null'
            examples:
              cross:
                summary: 'a cross rheometer file: time and two forces'
                value: |
                  time,F_parallel,F_perp
                  s,N,N
                  -5,0.000000,0.000000
                  -4.75,0.000221,0.000022
                  -4.5,0.000393,0.000039
                  -4.25,0.000528,0.000053
                  -4,0.000632,0.000063
                  -3.75,0.000713,0.000071
                  -3.5,0.000777,0.000078
                  -3.25,0.000826,0.000083
                  -3,0.000865,0.000086
                  -2.75,0.000895,0.000089
                  -2.5,0.000918,0.000092
                  -2.25,0.000936,0.000094
                  -2,0.000950,0.000095
                  -1.75,0.000961,0.000096
                  -1.5,0.000970,0.000097
                  -1.25,0.000976,0.000098
                  -1,0.000982,0.000098
                  -0.75,0.000986,0.000099
                  -0.5,0.000989,0.000099
                  -0.25,0.000991,0.000099
                  0,0.000600,0.000060
                  0.25,0.000688,0.000069
                  0.5,0.000757,0.000076
                  0.75,0.000811,0.000081
                  1,0.000853,0.000085
                  1.25,0.000885,0.000089
                  1.5,0.000911,0.000091
                  1.75,0.000930,0.000093
                  2,0.000946,0.000095
                  2.25,0.000958,0.000096
                  2.5,0.000967,0.000097
                  2.75,0.000974,0.000097
                  3,0.000980,0.000098
                  3.25,0.000984,0.000098
                  3.5,0.000988,0.000099
                  3.75,0.000991,0.000099
                  4,0.000993,0.000099
                  4.25,0.000994,0.000099
                  4.5,0.000996,0.000100
                  4.75,0.000997,0.000100
                  5,0.000997,0.000100
      responses:
        '200':
          description: How the file reads, and its problems if any
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Preview'
        '400':
          description: Bad parameter
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Not an experiment
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: File over the size limit
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '507':
          description: The lab's upload quota (`quota` says which), or the store, is full
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/jobs/{id}/data/{upload_id}:
    get:
      tags:
      - experiments
      summary: One upload's provenance.
      operationId: get_upload
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      - name: upload_id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/UploadRecord'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/data/{upload_id}/file:
    get:
      tags:
      - experiments
      summary: The file as it was received (its SHA-256 is the upload's `sha256`).
      operationId: get_upload_file
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      - name: upload_id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: The bytes
          content:
            application/octet-stream: {}
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/data/{upload_id}/series:
    get:
      tags:
      - experiments
      summary: |-
        One upload's derived series in Pa·s and in η0, beside its raw channels (file units), as
        CSV with a units row, or JSON `{columns: [{name, unit}], rows}`.
      operationId: get_upload_series
      parameters:
      - name: format
        in: query
        description: csv (default) or json
        required: false
        schema:
          type: string
          enum:
          - csv
          - json
      - name: id
        in: path
        required: true
        schema:
          type: string
      - name: upload_id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: 'The series: CSV with a units row (default), or with `format=json` `{job_id, upload_id, columns: [{name, unit}], rows}` (each row the columns'' values, `null` where a channel has none)'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/UploadSeriesJson'
            text/csv:
              schema:
                type: string
        '400':
          description: Bad parameter
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/figures/{name}:
    get:
      tags:
      - figures
      summary: |-
        A figure as SVG: `polar-eta12`, `polar-eta32` (sector maps, `rings`, out to `strain_max`,
        default γ = 2; angles without data hatched, angles following by symmetry outlined), `eta12`, `eta32`
        (against strain, one line per θ in θ order, θ < 0 dashed, errors as bars or a band, the legend
        or a θ colour bar beside the plot; full resolution unless `max_points`; the dashboard's
        options `normalised`, `log_strain`, `theta_deg`, `errors`), `features`
        (η12_min/η12_SS and η32(0⁺)/η12_SS against θ) and `harmonics` (of η32 against strain).
      operationId: get_figure
      parameters:
      - name: max_points
        in: query
        description: Downsample line figures (each angle an equal share); omit for full resolution
        required: false
        schema:
          type: integer
          format: int64
          minimum: 2
      - name: rings
        in: query
        description: Strain rings of polar maps, 1..=400, default 40
        required: false
        schema:
          type: integer
          format: int64
          maximum: 400
          minimum: 1
      - name: strain_max
        in: query
        description: 'Polar maps: outer radius in strain (default 2, where the transient is over; at most the data''s). Line figures eta12, eta32: the last strain drawn (default all)'
        required: false
        schema:
          type: number
          format: double
          exclusiveMinimum: 0
      - name: normalised
        in: query
        description: 'Line figures: each angle divided by its η12_SS (an experiment''s angles each by their own; needs the summary), else η/η0 (default false)'
        required: false
        schema:
          type: boolean
      - name: log_strain
        in: query
        description: 'Line figures: a logarithmic strain axis (the point at γ = 0 left out; default false)'
        required: false
        schema:
          type: boolean
      - name: theta_deg
        in: query
        description: 'Line figures: only these angles, comma-separated degrees (0,90,-90); each must have data. Default every angle'
        required: false
        schema:
          type: string
          pattern: ^\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*(,\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?\s*)*$
      - name: errors
        in: query
        description: 'Line figures: the points'' standard errors drawn, as bars (simulations) or a band (an experiment''s noise level); default true'
        required: false
        schema:
          type: boolean
      - name: quantity
        in: query
        description: 'polar-residual: the residuals of eta12 or eta32 (default eta12 when the fit fitted it)'
        required: false
        schema:
          type: string
          enum:
          - eta12
          - eta32
      - name: id
        in: path
        required: true
        schema:
          type: string
      - name: name
        in: path
        description: polar-eta12.svg, polar-eta32.svg, eta12.svg, eta32.svg, features.svg, harmonics.svg, or polar-residual.svg (a fit's residuals)
        required: true
        schema:
          type: string
      responses:
        '200':
          description: The figure
          content:
            image/svg+xml: {}
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: No such job or figure
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: The figure needs the summary, which the job has not got yet
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: The job has more stored points than one response may read to draw (--max-response-points); `errors[0].field` is id
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/polar:
    get:
      tags:
      - figures
      summary: |-
        The polar sector grid of η12 or η32 over (γ, θ), normalised by η12_SS, with angles the
        job did not compute filled by the symmetries η12(−θ) = η12(θ), η32(−θ) = −η32(θ).
      operationId: get_polar
      parameters:
      - name: quantity
        in: query
        description: eta12 (default) or eta32
        required: false
        schema:
          type: string
          enum:
          - eta12
          - eta32
      - name: half
        in: query
        description: full (default), upper (θ in [0, 180]) or lower (θ in [-180, 0])
        required: false
        schema:
          type: string
          enum:
          - full
          - upper
          - lower
      - name: rings
        in: query
        description: Equal strain rings, 1..=400, default 40
        required: false
        schema:
          type: integer
          format: int64
          maximum: 400
          minimum: 1
      - name: strain_max
        in: query
        description: Outer radius in strain (at most the data's; to put two sources on one strain axis)
        required: false
        schema:
          type: number
          format: double
          exclusiveMinimum: 0
      - name: residuals
        in: query
        description: 'A fit job: the map of its residuals (data − model)/σ at the fitted points (`residual` true, the radius the fitted window''s end, θ ≥ 0 only when every fitted angle is) instead of its model''s η/η12_SS; default false'
        required: false
        schema:
          type: boolean
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PolarGrid'
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: No summary (η12_SS) yet
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: The job has more stored points than one response may read, or the grid asked (angles × rings, a sector weighing 20 points) more than one response may hold (--max-response-points); `errors[0].field` is id or rings
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/preshear:
    get:
      tags:
      - jobs
      summary: |-
        A simulation's preshear: η12 against preshear strain (mean over replicas), with η12_SS
        and the window of strain it is the mean of, from the moment every replica's preshear is
        done (before the job ends: the branches are normalised by this η12_SS).
      operationId: get_preshear
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PreshearSeries'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: 'No preshear series: not a simulation, or its preshear is not done yet'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/provenance:
    get:
      tags:
      - jobs
      operationId: get_provenance
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ProvenanceView'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/series:
    get:
      tags:
      - jobs
      summary: |-
        A job's points, streamed row by row (never built whole in memory): CSV with the columns
        of `shearlab run`, or JSON `{job_id, columns: [{name, unit}], rows: [[...]]}`.
      operationId: get_series
      parameters:
      - name: theta_deg
        in: query
        required: false
        schema:
          type: number
          format: double
      - name: from_strain
        in: query
        required: false
        schema:
          type: number
          format: double
      - name: to_strain
        in: query
        required: false
        schema:
          type: number
          format: double
      - name: max_points
        in: query
        description: 'Downsample for display: each angle gets an equal share (at least its first and last point); omit for full resolution'
        required: false
        schema:
          type: integer
          format: int64
          maximum: 10000000
          minimum: 2
      - name: format
        in: query
        description: csv (default) or json
        required: false
        schema:
          type: string
          enum:
          - csv
          - json
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: 'The series: CSV (`format=csv`, the default) or JSON (`format=json`)'
          content:
            application/json: {}
            text/csv: {}
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/stream:
    get:
      tags:
      - streams
      summary: Stream a job's points over a WebSocket (message format in the module documentation).
      operationId: stream_job
      parameters:
      - name: after_seq
        in: query
        description: 'Replay stored points after this sequence number first (-1: all).'
        required: false
        schema:
          type: integer
          format: int64
          minimum: -1
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '101':
          description: 'WebSocket: points, lagged and status messages'
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: Too many streams open for the token or the lab
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/summary:
    get:
      tags:
      - jobs
      summary: The analysis summary, accuracy and timing of a finished job.
      operationId: get_summary
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SummaryView'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: No summary yet
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/jobs/{id}/trajectory:
    get:
      tags:
      - experiments
      summary: |-
        Stage displacements (x along the preshear direction e1, z along e3) versus time that
        realise the protocol, with start positions that centre each path in the stroke.
      operationId: get_trajectory
      parameters:
      - name: theta_deg
        in: query
        description: 'One angle of the protocol (default: all); θ experiments only'
        required: false
        schema:
          type: number
          format: double
      - name: program
        in: query
        description: 'One program of the protocol, by index (default: all); program experiments only'
        required: false
        schema:
          type: integer
          format: int64
          minimum: 0
      - name: dt_s
        in: query
        description: 'Sampling interval, s (default: 0.01 strain); the samples of every angle answered count against the response budget'
        required: false
        schema:
          type: number
          format: double
          exclusiveMinimum: 0
      - name: format
        in: query
        description: json (default) or csv
        required: false
        schema:
          type: string
          enum:
          - csv
          - json
      - name: id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: 'The stage paths: JSON (the default) or CSV (`format=csv`)'
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/TrajectoryView'
            text/csv: {}
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Not an experiment
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: More samples (angles × samples per angle) than one response may hold (--max-response-points); `errors[0].field` is dt_s
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/openapi.json:
    get:
      tags:
      - service
      summary: This document.
      operationId: openapi_json
      responses:
        '200':
          description: OpenAPI 3.1 document
          content:
            application/json: {}
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/preshear-states:
    get:
      tags:
      - jobs
      summary: The caller's lab's stored preshear states and their limits.
      operationId: list_preshear_states
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PreshearStateList'
          links:
            delete_preshear_state:
              operationId: delete_preshear_state
              parameters:
                state_hash: $response.body#/states/0/state_hash
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /api/v1/preshear-states/{state_hash}:
    delete:
      tags:
      - jobs
      summary: |-
        Delete one of the lab's stored preshear states (`write` scope): a later job with that
        preshear computes it again (and keeps it again). The jobs that used it are unchanged.
      operationId: delete_preshear_state
      parameters:
      - name: state_hash
        in: path
        description: The state's key (`state_hash` of the list)
        required: true
        schema:
          type: string
      responses:
        '204':
          description: Deleted
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: No such state in the caller's lab
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/tokens:
    get:
      tags:
      - access
      summary: The tokens of the caller's lab, newest first (never their secrets).
      operationId: list_tokens
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/TokenList'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
    post:
      tags:
      - access
      summary: Create a token for the caller's lab (admin scope).
      operationId: create_token
      requestBody:
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/TokenRequest'
        required: true
      responses:
        '201':
          description: Created
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/CreatedToken'
          links:
            revoke_token:
              operationId: revoke_token
              parameters:
                token_id: $response.body#/id
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: A scope above the caller's
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: The body is larger than the server accepts (`errors[0].field` is body)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/tokens/{token_id}:
    delete:
      tags:
      - access
      summary: |-
        Revoke one of the lab's tokens: it, and every token made from it (its children and
        theirs), stop working at once. A token made through the API may revoke only itself and
        the tokens made from it; a token made with `shearlab admin create-token` (the lab's
        root), any token of its lab.
      operationId: revoke_token
      parameters:
      - name: token_id
        in: path
        required: true
        schema:
          type: string
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/TokenRecord'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: A token made through the API revoking a token it did not make
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
  /api/v1/whoami:
    get:
      tags:
      - access
      summary: 'Who is asking: lab, scope, the token and its limits.'
      operationId: whoami
      responses:
        '200':
          description: OK
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/WhoAmI'
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
  /healthz:
    get:
      tags:
      - service
      summary: Liveness, database reachability, and whether the store takes writes.
      operationId: healthz
      responses:
        '200':
          description: ok
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: 'The database is unreachable, or its last write failed (a full disk) and a probe write still fails: `{"store": "write failed at <UTC>, <what>: <error>"}`'
  /metrics:
    get:
      tags:
      - service
      summary: Prometheus text exposition.
      operationId: metrics
      responses:
        '200':
          description: Prometheus text format
          content:
            text/plain: {}
        '400':
          description: 'A bad or unknown query parameter (or body): `errors[0].field` names it'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No token, or an unknown, expired or revoked one
          headers:
            WWW-Authenticate:
              schema:
                type: string
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '403':
          description: The token's scope does not allow this
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '405':
          description: The path is not served with this method; `Allow` lists those it is
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '408':
          description: No answer within the server's request timeout (`--timeout`)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '414':
          description: The request target is longer than the server reads (16 KiB); a target past the HTTP layer's head limit is refused there, with an empty body
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: A limit of the token is reached (request rate, active jobs, upload bytes, heavy reads at once)
          headers:
            Retry-After:
              schema:
                type: integer
              description: Seconds to wait
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - bearer: []
      - cookie: []
components:
  schemas:
    BootstrapSpec:
      type: object
      description: '`fit.bootstrap`.'
      required:
      - samples
      properties:
        samples:
          type: integer
          format: int32
          description: Resamples, in [10, 10 000].
          minimum: 0
        seed:
          type:
          - integer
          - 'null'
          format: int64
          description: 'Seed of the resampling (default: `fit.seed`, or 1 for a local search).'
          minimum: 0
      additionalProperties: false
    ChannelGain:
      type: object
      description: |-
        One channel's calibration: its gain (N or N·m per volt, or per mV/V with
        `excitation_v`) and offset (N or N·m).
      required:
      - gain
      properties:
        gain:
          type: number
          format: double
        offset:
          type: number
          format: double
      additionalProperties: false
    CompareSource:
      type: object
      description: One source of a comparison.
      required:
      - kind
      - job_id
      - eta12_ss
      - points
      - features
      properties:
        eta12_ss:
          type: number
          format: double
          description: The η12_SS this source is normalised by, η0.
        features:
          type: object
          description: Its features at this angle (analysis summary), and for an experiment their errors.
        job_id:
          type: string
        kind:
          type: string
        label:
          type:
          - string
          - 'null'
        points:
          type: integer
          minimum: 0
        uncertainty:
          type:
          - object
          - 'null'
          description: The features' errors (an experiment's); `null` for a model.
    CompareView:
      type: object
      required:
      - phi
      - theta_deg
      - reference
      - sources
      - columns
      - rows
      - rms_residuals
      properties:
        columns:
          type: array
          items:
            type: object
          description: '`[{name, unit}]`; viscosities in units of each source''s own η12_SS.'
        phi:
          type: number
          format: double
        reference:
          type: string
          description: The source the others are compared with (the axis is its strains).
        rms_residuals:
          type: array
          items:
            type: object
          description: '`[{column, rms, rows}]` of each residual column.'
        rows:
          type: array
          items:
            type: array
            items:
              type: number
              format: double
        sources:
          type: array
          items:
            $ref: '#/components/schemas/CompareSource'
        theta_deg:
          type: number
          format: double
    Compat:
      type: string
      description: Compatibility modes of the simulation.
      enum:
      - lfdem
    ContactDampingSpec:
      oneOf:
      - type: string
        enum:
        - frozen_lubrication
      - type: object
        required:
        - relaxation_time
        properties:
          relaxation_time:
            type: number
            format: double
      description: |-
        How contacting pairs are damped: `"frozen_lubrication"` (Mari et al. 2014, default) or
        `{"relaxation_time": τ_n}` (LF_DEM's dashpot, c_n = 4 kn τ_n).
    CostLimits:
      type: object
      description: |-
        The cost limits of this server (`serve --max-job-particle-strain`,
        `--max-job-memory-bytes`).
      required:
      - max_job_particle_strain
      - max_job_memory_bytes
      properties:
        max_job_memory_bytes:
          type: number
          format: double
        max_job_particle_strain:
          type: number
          format: double
    CreatedToken:
      allOf:
      - $ref: '#/components/schemas/TokenRecord'
      - type: object
        required:
        - token
        properties:
          token:
            type: string
            description: '`Authorization: Bearer <token>`.'
      description: 'A created token: its text is shown here once and never again.'
    Decimal:
      type: string
      enum:
      - point
      - comma
    DemJobSpec:
      type: object
      title: A dem job
      description: A job as submitted, and (after [`parse`]) with every default filled in.
      required:
      - kind
      - phi
      - protocol
      properties:
        dem:
          oneOf:
          - $ref: '#/components/schemas/DemParams'
            description: Particle-simulation parameters; only for `kind = "dem"`.
          - type: 'null'
        kind:
          type: string
          enum:
          - dem
        label:
          type:
          - string
          - 'null'
          maxLength: 500
          pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
        phi:
          type: number
          format: double
          description: Solid volume fraction.
          maximum: 0.64
          exclusiveMinimum: 0
        protocol:
          $ref: '#/components/schemas/Protocol'
        tags:
          type: array
          items:
            type: string
            maxLength: 64
            minLength: 1
            pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
          maxItems: 32
        tolerance:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Accuracy asked for. GW: relative tolerance of the adaptive integrator (default 1e-9;
            the exact method is accurate to rounding whatever this says). DEM: the standard error
            of η12/η12_SS wanted at every output point; replicas are added (new seeds, same
            protocol) until it is reached or `dem.max_replicas` is hit. Without it a DEM job runs
            `dem.replicas` and reports the error achieved.
          maximum: 1
          minimum: 0.001
      additionalProperties: false
    DemParams:
      type: object
      description: |-
        Particle-simulation parameters (see `docs/dem-method.md`; defaults are the paper-like
        values of its parameter table).
      properties:
        checkpoint_every_strain:
          type: number
          format: double
          description: |-
            Strain between checkpoints of each running branch (one is also taken at the end of
            the preshear); an interrupted job resumes from its last one. Does not change results,
            so it is not part of the content hash.
          maximum: 1000
          minimum: 0.01
        compat:
          oneOf:
          - $ref: '#/components/schemas/Compat'
            description: |-
              `"lfdem"`: the reference code's numerical choices (Y^M in the rotational stresslet,
              contact relaxation time 1e-3 unless `contact_damping` says otherwise).
          - type: 'null'
        contact_damping:
          oneOf:
          - type: string
            enum:
            - frozen_lubrication
          - type: object
            required:
            - relaxation_time
            properties:
              relaxation_time:
                type: number
                format: double
                maximum: 1
                exclusiveMinimum: 0
          description: |-
            How contacting pairs are damped: `"frozen_lubrication"` (Mari et al. 2014, default) or
            `{"relaxation_time": τ_n}` (LF_DEM's dashpot, c_n = 4 kn τ_n).
        initial:
          type:
          - string
          - 'null'
          description: |-
            Start from this LF_DEM file (relative path, no `..`) instead of a generated packing:
            a configuration (text, first line `# np1 np2 vf lx ly lz …`) or a binary restart
            state (`LF_DEM -n conf.bin`: positions, radii, box, Lees–Edwards offset and contact
            springs, docs/dem-lfdem.md); `n` and `size_ratio` are then taken from the file. With
            `protocol.preshear: {"strain": 0}` the state is taken as steady: no preshear of our
            own, η12_SS is its stress along e1, and every angle rotates from it.
        initial_sha256:
          type:
          - string
          - 'null'
          description: |-
            SHA-256 (hex) of the `dem.initial` file's contents. A server fills it in at
            submission from the file it read (and `shearlab run` from its own read), so that the
            content hash and the preshear key name the contents, not just the file's name; given,
            it must match the file. A run whose file no longer has it fails.
        kn:
          oneOf:
          - type: number
            description: fixed stiffness, units F0/a
            maximum: 100000000
            exclusiveMinimum: 0
          - type: string
            description: tuned during the run towards a 5 % overlap
            enum:
            - auto
          description: |-
            Normal and tangential contact stiffness, units F0/a, or `"auto"`: LF_DEM's tuning
            towards a 5 % overlap / tangential stretch (docs/dem-method.md §3), starting from 1e4 / 5e3.
        kt:
          oneOf:
          - type: number
            description: fixed stiffness, units F0/a
            maximum: 100000000
            minimum: 0
          - type: string
            description: tuned during the run towards a 5 % overlap
            enum:
            - auto
        lubrication:
          $ref: '#/components/schemas/LubricationSpec'
        max_displacement:
          type: number
          format: double
          description: Largest displacement per time step, units of the small radius.
          maximum: 0.1
          exclusiveMinimum: 0
        max_n:
          type:
          - integer
          - 'null'
          description: '`n: "auto"`: the largest size it may grow to (default 2000).'
          maximum: 100000
          minimum: 50
        max_replicas:
          type: integer
          format: int32
          description: Cap on the replicas a `tolerance` may add.
          maximum: 64
          minimum: 1
        mu:
          type: number
          format: double
          description: Friction coefficient μ.
          maximum: 10
          minimum: 0
        n:
          oneOf:
          - type: integer
            description: number of particles
            maximum: 100000
            minimum: 50
          - type: string
            description: 'with a tolerance: n_start, then doubled while the finite-size shift exceeds it, up to max_n'
            enum:
            - auto
          description: |-
            Number of particles, or `"auto"` with a `tolerance`: run `n_start`, then twice as
            many, and grow only while the finite-size shift between two sizes exceeds the
            tolerance, up to `max_n` (docs/job-schema.md, "The size a tolerance needs").
        n_start:
          type:
          - integer
          - 'null'
          description: '`n: "auto"`: the first size (default 250).'
          maximum: 100000
          minimum: 50
        output_every_strain:
          type: number
          format: double
          description: Strain between output points (before and after the rotation).
          maximum: 1
          minimum: 0.0001
        replicas:
          type: integer
          format: int32
          description: |-
            Independent packings (seeds seed, seed+1, …), each with its own preshear; every
            output point is their mean, with the standard error over replicas.
          maximum: 64
          minimum: 1
        seed:
          type: integer
          format: int64
          description: Seed of the packing.
          minimum: 0
        size_ratio:
          type: number
          format: double
          description: Radius ratio of the two species (equal volume fractions).
          maximum: 2
          minimum: 1
      additionalProperties: false
    Directed:
      type: object
      description: A direction held for a strain.
      required:
      - direction_deg
      - strain
      properties:
        direction_deg:
          type: number
          format: double
          maximum: 360
          minimum: -360
        strain:
          type: number
          format: double
          maximum: 1000000
          exclusiveMinimum: 0
      additionalProperties: false
    EmptySector:
      type: object
      description: 'An angular range of the map that no computed angle (nor its mirror) covers: drawn empty.'
      required:
      - theta_from_deg
      - theta_to_deg
      properties:
        theta_from_deg:
          type: number
          format: double
          description: Angular extent in degrees (from < to; may pass ±180 in a full disc).
        theta_to_deg:
          type: number
          format: double
    Encoding:
      type: string
      enum:
      - utf8
      - utf8-bom
      - utf16-le
      - utf16-be
      - windows-1252
      - latin-1
    Estimate:
      type: object
      description: The estimate of one job.
      required:
      - points
      - expected
      - bound
      - reused_tracks
      - calibration
      properties:
        bound:
          $ref: '#/components/schemas/Work'
          description: |-
            The most the job can take (a tolerance's `max_replicas`, `"auto"`'s `max_n`): the
            server's limits are checked against it.
        calibration:
          type: string
          description: The calibration the figures come from.
        expected:
          $ref: '#/components/schemas/Work'
          description: |-
            What runs first: the replicas asked (or a tolerance's pilot), the first two sizes of
            `dem.n: "auto"`.
        points:
          type: number
          format: double
          description: Points the job stores (every angle's outputs, the preshear's for a simulation).
        reused_tracks:
          type: integer
          description: Tracks left out because they are derived or reused (`accuracy.reused` says which).
          minimum: 0
    EstimateView:
      type: object
      description: A spec's estimate and whether this server would take it.
      required:
      - estimate
      - refused
      - limits
      properties:
        estimate:
          $ref: '#/components/schemas/Estimate'
        limits:
          $ref: '#/components/schemas/CostLimits'
          description: This server's limits the estimate is checked against.
        refused:
          type: array
          items:
            $ref: '#/components/schemas/LimitBreach'
          description: |-
            The limits the job passes, if any: submitting it would be refused (422) with the
            same message. Empty: within every limit.
    ExperimentJobSpec:
      type: object
      title: A experiment job
      description: A job as submitted, and (after [`parse`]) with every default filled in.
      required:
      - kind
      - phi
      - protocol
      - instrument
      - sample
      properties:
        date:
          type:
          - string
          - 'null'
          description: When it was run (free form, e.g. ISO 8601).
          maxLength: 64
        instrument:
          oneOf:
          - $ref: '#/components/schemas/Instrument'
            description: The cross rheometer; only for `kind = "experiment"` (required there).
          - type: 'null'
        instrument_profile:
          oneOf:
          - $ref: '#/components/schemas/InstrumentProfile'
            description: |-
              How the instrument's software writes its exports (column names, units, the force
              sensor's axes): every upload of the job goes through it; an upload's own `columns`
              win over it. Only for `kind = "experiment"`.
          - type: 'null'
        kind:
          type: string
          enum:
          - experiment
        label:
          type:
          - string
          - 'null'
          maxLength: 500
          pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
        notes:
          type:
          - string
          - 'null'
          maxLength: 10000
        operator:
          type:
          - string
          - 'null'
          description: Who ran the experiment.
          maxLength: 500
        phi:
          type: number
          format: double
          description: Solid volume fraction.
          exclusiveMaximum: 1
          exclusiveMinimum: 0
        protocol:
          $ref: '#/components/schemas/Protocol'
        sample:
          oneOf:
          - $ref: '#/components/schemas/Sample'
            description: The suspension; only for `kind = "experiment"` (required there).
          - type: 'null'
        tags:
          type: array
          items:
            type: string
            maxLength: 64
            minLength: 1
            pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
          maxItems: 32
        tolerance:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Accuracy asked for. GW: relative tolerance of the adaptive integrator (default 1e-9;
            the exact method is accurate to rounding whatever this says). DEM: the standard error
            of η12/η12_SS wanted at every output point; replicas are added (new seeds, same
            protocol) until it is reached or `dem.max_replicas` is hit. Without it a DEM job runs
            `dem.replicas` and reports the error achieved.
      additionalProperties: false
    Failure:
      type: object
      description: Why a job failed, machine readable (`reason`) and for people (`message`).
      required:
      - reason
      - message
      properties:
        message:
          type: string
        reason:
          $ref: '#/components/schemas/FailureReason'
    FailureReason:
      type: string
      description: Machine-readable class of a failure (the same names on the wire and in the database).
      enum:
      - invalid
      - jammed
      - engine_error
      - internal
      - store_error
    FitAngle:
      type: object
      description: |-
        One angle of the target (or one of its flow programs): its points in strain order, each
        column a list.
      required:
      - theta_deg
      - eta12_ss
      - strain
      - eta12
      - eta32
      properties:
        eta12:
          type: array
          items:
            type: number
            format: double
        eta12_err:
          type:
          - array
          - 'null'
          items:
            type: number
            format: double
          description: Standard errors (noise of one sample, replica errors); absent where the target has none.
        eta12_ss:
          type: number
          format: double
          description: η12 of this angle's preshear state (an experiment's angles each have their own).
        eta32:
          type: array
          items:
            type: number
            format: double
        eta32_err:
          type:
          - array
          - 'null'
          items:
            type: number
            format: double
        program:
          type:
          - integer
          - 'null'
          format: int32
          description: |-
            The program's index in `protocol.programs` when the target ran flow programs; the
            points then carry their `segment` and `segment_strain`, and `strain` counts from the
            program's start.
          minimum: 0
        segment:
          type:
          - array
          - 'null'
          items:
            type: integer
            format: int32
            minimum: 0
        segment_strain:
          type:
          - array
          - 'null'
          items:
            type: number
            format: double
        strain:
          type: array
          items:
            type: number
            format: double
        target:
          type:
          - integer
          - 'null'
          format: int32
          description: 'A series fit: the index in `fit.target` of the target this angle is of.'
          minimum: 0
        theta_deg:
          type: number
          format: double
          description: The angle; for a program, the program's index (the key its points are grouped by).
      additionalProperties: false
    FitData:
      type: object
      description: The target's data as fitted (η in units of η0).
      required:
      - source
      - angles
      properties:
        angles:
          type: array
          items:
            $ref: '#/components/schemas/FitAngle'
        source:
          type: string
          description: '`"experiment"`, `"dem"` or `"file"` (a series of several kinds: `"series"`).'
        targets:
          type:
          - array
          - 'null'
          items:
            $ref: '#/components/schemas/FitMember'
          description: |-
            A series fit: its targets in the order of `fit.target`, each with its own φ (the
            angles say whose they are by `target`).
      additionalProperties: false
    FitJobSpec:
      type: object
      title: A fit job
      description: A job as submitted, and (after [`parse`]) with every default filled in.
      required:
      - kind
      - fit
      properties:
        fit:
          oneOf:
          - $ref: '#/components/schemas/FitSpec'
            description: |-
              What a fit frees, fits to, and the target's data; only for `kind = "fit"` (required
              there). A fit's `gw` block holds the values of the parameters it keeps fixed.
          - type: 'null'
        gw:
          oneOf:
          - $ref: '#/components/schemas/GwParams'
            description: GW model parameters; only for `kind = "gw"`. Missing fields take the paper's values.
          - type: 'null'
        kind:
          type: string
          enum:
          - fit
        label:
          type:
          - string
          - 'null'
          maxLength: 500
          pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
        phi:
          type: number
          format: double
          description: Solid volume fraction.
          exclusiveMaximum: 1
          exclusiveMinimum: 0
        protocol:
          $ref: '#/components/schemas/Protocol'
        tags:
          type: array
          items:
            type: string
            maxLength: 64
            minLength: 1
            pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
          maxItems: 32
      additionalProperties: false
    FitMember:
      type: object
      description: One target of a series fit.
      required:
      - target
      - phi
      - source
      properties:
        phi:
          type: number
          format: double
          description: Its volume fraction (each target is solved at its own).
        source:
          type: string
          description: '`"experiment"` or `"dem"`.'
        target:
          type: string
          description: Its id.
      additionalProperties: false
    FitModel:
      type: string
      enum:
      - gw
    FitQuantity:
      type: string
      enum:
      - eta12
      - eta32
    FitSearch:
      type: string
      description: How a fit searches for its minimum.
      enum:
      - global
      - local
    FitSpec:
      type: object
      description: The `fit` block.
      required:
      - target
      - parameters
      properties:
        bootstrap:
          oneOf:
          - $ref: '#/components/schemas/BootstrapSpec'
            description: |-
              Refits to resampled data (`{"samples": N}`): percentile intervals and the
              parameters' spread. Its seed defaults to the search's (or 1) and is recorded.
          - type: 'null'
        data:
          oneOf:
          - $ref: '#/components/schemas/FitData'
            description: The target's data, written by the service from `target` (never sent by a client).
          - type: 'null'
        fit_to:
          $ref: '#/components/schemas/FitTo'
        max_evaluations:
          type:
          - integer
          - 'null'
          format: int64
          description: 'Most model evaluations of the whole search (default: every start''s iteration cap).'
          minimum: 0
        max_iterations:
          type:
          - integer
          - 'null'
          format: int32
          description: |-
            Most Levenberg–Marquardt iterations (each one Jacobian and at least one trial step)
            of each start.
          minimum: 0
        model:
          $ref: '#/components/schemas/FitModel'
          description: The model fitted; only `"gw"`.
        parameters:
          type: object
          description: |-
            The parameters freed, by name (`alpha0`, `chi0`, `beta`, `phi_j`, `phi_rcp`); the others
            keep the values of the `gw` block (or its defaults).
        per_target:
          type:
          - array
          - 'null'
          items:
            type: string
          description: |-
            A series only: the freed parameters fitted per target (each target its own value,
            with the start and bounds of `parameters`); the others are shared by every target.
        search:
          oneOf:
          - $ref: '#/components/schemas/FitSearch'
            description: |-
              `global` (default): Levenberg–Marquardt from `starts` points spread over the bounds
              (the parameters' `start` one of them), the best minimum the answer; `local`: from
              `start` alone.
          - type: 'null'
        seed:
          type:
          - integer
          - 'null'
          format: int64
          description: 'Seed of a global search''s design (default 1): the same seed, the same starts.'
          minimum: 0
        starts:
          type:
          - integer
          - 'null'
          format: int32
          description: Starts of a global search (default 8 · 2^k for k freed parameters, at most 256).
          minimum: 0
        target:
          $ref: '#/components/schemas/FitTarget'
          description: |-
            Id of the job fitted to: an experiment with data or a finished DEM job (the CLI: the
            file's name); or a list of them, a series fitted with one parameter set.
      additionalProperties: false
    FitTarget:
      oneOf:
      - type: string
      - type: array
        items:
          type: string
      description: 'What a fit is fitted to: one job, or a series of jobs fitted at once.'
    FitTo:
      type: object
      description: Which data are fitted.
      properties:
        normalised:
          type: boolean
          description: |-
            Each quantity divided by η12_SS (the data by each angle's own, the model by its own);
            default true. False: in units of η0, as stored.
        quantities:
          type: array
          items:
            $ref: '#/components/schemas/FitQuantity'
          description: '`eta12`, `eta32` or both (default both).'
        strain_max:
          type:
          - number
          - 'null'
          format: double
        strain_min:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Fit strains in [strain_min, strain_max] after the rotation. Default strain_min: the
            target's first usable strain (an experiment's instrument, 0.02 for a simulation);
            strain_max: all.
        theta_deg:
          type:
          - array
          - 'null'
          items:
            type: number
            format: double
          description: Angles fitted (each must be one of the target's); default all of them.
      additionalProperties: false
    ForceAxes:
      type: string
      description: How the sensor's Fx/Fz axes sit.
      enum:
      - flow
      - stage
    Format:
      type: string
      enum:
      - csv
      - instrument-text
      - json
      - trios-json
      - rheoml
    GeneralFlow:
      type: object
      description: A constant velocity gradient of any kind (extension, mixed flows).
      required:
      - velocity_gradient
      - strain
      properties:
        strain:
          type: number
          format: double
          maximum: 1000000
          exclusiveMinimum: 0
        velocity_gradient:
          type: array
          items:
            type: array
            items:
              type: number
              format: double
            maxItems: 3
            minItems: 3
          description: 'Rows of L: `velocity_gradient[a][b] = ∂u_a/∂x_b`.'
          maxItems: 3
          minItems: 3
      additionalProperties: false
    Geometry:
      oneOf:
      - type: object
        description: 'Parallel plates: the stress at the rim, τ_R = 2M / (π R³) (Newtonian).'
        required:
        - radius_m
        - gap_m
        - kind
        properties:
          gap_m:
            type: number
            format: double
            description: Gap h, m.
          kind:
            type: string
            enum:
            - parallel_plate
          radius_m:
            type: number
            format: double
            description: Plate radius R, m.
      - type: object
        description: 'Cone and plate: a uniform stress, τ = 3M / (2π R³).'
        required:
        - radius_m
        - angle_deg
        - kind
        properties:
          angle_deg:
            type: number
            format: double
            description: Cone angle α, degrees.
          kind:
            type: string
            enum:
            - cone_plate
          radius_m:
            type: number
            format: double
            description: Cone radius R, m.
      description: 'The measuring geometry of a rotational rheometer: how a torque becomes a stress.'
    GwJobSpec:
      type: object
      title: A gw job
      description: A job as submitted, and (after [`parse`]) with every default filled in.
      required:
      - kind
      - phi
      - protocol
      properties:
        gw:
          oneOf:
          - $ref: '#/components/schemas/GwParams'
            description: GW model parameters; only for `kind = "gw"`. Missing fields take the paper's values.
          - type: 'null'
        kind:
          type: string
          enum:
          - gw
        label:
          type:
          - string
          - 'null'
          maxLength: 500
          pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
        output:
          $ref: '#/components/schemas/OutputSpec'
          description: Output strains (GW); a DEM job outputs every `dem.output_every_strain` instead.
        phi:
          type: number
          format: double
          description: Solid volume fraction.
          exclusiveMaximum: 1
          exclusiveMinimum: 0
        protocol:
          $ref: '#/components/schemas/Protocol'
        tags:
          type: array
          items:
            type: string
            maxLength: 64
            minLength: 1
            pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
          maxItems: 32
        tolerance:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Accuracy asked for. GW: relative tolerance of the adaptive integrator (default 1e-9;
            the exact method is accurate to rounding whatever this says). DEM: the standard error
            of η12/η12_SS wanted at every output point; replicas are added (new seeds, same
            protocol) until it is reached or `dem.max_replicas` is hit. Without it a DEM job runs
            `dem.replicas` and reports the error achieved.
          maximum: 0.1
          minimum: 1e-14
      additionalProperties: false
    GwMethod:
      type: string
      description: Solution method of the GW fabric equation.
      enum:
      - exact
      - adaptive
    GwParams:
      type: object
      description: |-
        GW model parameters (see `docs/gw-model.md`). The defaults are the values in the
        text of the shear-rotation paper; the caption of its Fig. 3 swaps `alpha0` and `chi0`.
      properties:
        alpha0:
          type: number
          format: double
          maximum: 1000000
          minimum: 0
        beta:
          type: number
          format: double
          maximum: 10000
          exclusiveMinimum: 0
        chi0:
          type: number
          format: double
          maximum: 1000000
          minimum: 0
        method:
          $ref: '#/components/schemas/GwMethod'
          description: How the fabric ODE is solved.
        phi_j:
          type: number
          format: double
          exclusiveMaximum: 1
          exclusiveMinimum: 0
        phi_rcp:
          type: number
          format: double
          exclusiveMaximum: 1
          exclusiveMinimum: 0
      additionalProperties: false
    Half:
      type: string
      description: Which part of the disc.
      enum:
      - full
      - upper
      - lower
    Instrument:
      type: object
      description: |-
        The instrument. `type` `"cross"` (the default): the cross rheometer, two plates on
        perpendicular linear stages (x along the preshear direction e1, z along its vorticity
        e3), a biaxial force sensor under the lower plate. `"rotational"`: a conventional
        rotational rheometer (reversals θ = 180 and continued shear θ = 0 only; η32 is not
        measured), whose files give stress, rate, viscosity or torque.
      properties:
        first_usable_strain:
          type: number
          format: double
          description: |-
            Lowest usable strain after the rotation (below it the stages are still settling on
            the new direction): the strain where η at 0⁺ is read. The paper's ≈ 1e-2.
          maximum: 1
          exclusiveMinimum: 0
        gap_m:
          type: number
          format: double
          description: Gap between the plates, m.
          maximum: 0.1
          exclusiveMinimum: 0
        geometry:
          oneOf:
          - $ref: '#/components/schemas/Geometry'
            description: |-
              A rotational rheometer's geometry, to convert a torque to a stress:
              `{"kind": "parallel_plate", "radius_m", "gap_m"}` or `{"kind": "cone_plate",
              "radius_m", "angle_deg"}`.
          - type: 'null'
        plate_area_m2:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Area S of the upper plate, m² (the cross rheometer's; a rotational rheometer needs
            none).
          maximum: 1
          exclusiveMinimum: 0
        stroke_m:
          type: number
          format: double
          description: Travel of each stage, m.
          maximum: 10
          exclusiveMinimum: 0
        type:
          $ref: '#/components/schemas/InstrumentType'
          description: '`cross` (default) or `rotational`.'
      additionalProperties: false
    InstrumentProfile:
      type: object
      description: 'The instrument profile of an experiment job: how its software names and orients things.'
      properties:
        columns:
          type: object
          description: |-
            Channel → the column's name in this instrument's exports, optionally with its unit:
            `{"F_parallel": "Force parallel", "F_perp": "Kraft 2 [mN]"}`. Channels: time,
            F_parallel, F_perp, Fx, Fz, x, z, theta_deg, index; a rotational rheometer's
            shear_stress, shear_rate, viscosity, strain, torque, deflection_angle.
          additionalProperties:
            type: string
          propertyNames:
            type: string
        force_axes:
          oneOf:
          - $ref: '#/components/schemas/ForceAxes'
            description: The sensor's axes, needed for Fx/Fz columns.
          - type: 'null'
        name:
          type:
          - string
          - 'null'
          description: Instrument and software, for the record (e.g. "cross rheometer, RheoCompass 1.30").
        sensor:
          oneOf:
          - $ref: '#/components/schemas/Sensor'
            description: |-
              A six-axis sensor recorded as raw voltages: its calibration, zero and stage axes
              (the forces are then on the stage axes).
          - type: 'null'
      additionalProperties: false
    InstrumentType:
      type: string
      description: Which instrument measured an experiment.
      enum:
      - cross
      - rotational
    JobEvent:
      type: object
      description: A status change, as sent on `GET /api/v1/events`.
      required:
      - id
      - kind
      - status
      - progress
      - points
      - phi
      properties:
        id:
          type: string
        kind:
          type: string
        phi:
          type: number
          format: double
        points:
          type: integer
          format: int64
        progress:
          type: number
          format: double
        progress_detail:
          type:
          - object
          - 'null'
          description: What the job reports beside its fraction (a fit's starts and best χ²/dof).
        status:
          $ref: '#/components/schemas/JobStatus'
    JobList:
      type: object
      required:
      - jobs
      properties:
        jobs:
          type: array
          items:
            $ref: '#/components/schemas/JobView'
        next_cursor:
          type:
          - string
          - 'null'
          description: Pass as `cursor` for the next (older) page; absent on the last page.
    JobRecord:
      type: object
      description: A job as stored.
      required:
      - id
      - kind
      - status
      - progress
      - phi
      - tags
      - spec
      - spec_hash
      - priority
      - attempts
      - created_at
      - points
      - jammed
      - lab
      properties:
        attempts:
          type: integer
          format: int64
        cpu_s:
          type:
          - number
          - 'null'
          format: double
        created_at:
          type: integer
          format: int64
          description: Unix milliseconds.
        error:
          oneOf:
          - $ref: '#/components/schemas/Failure'
          - type: 'null'
        estimate:
          type:
          - object
          - 'null'
          description: |-
            The cost estimated at submission (`job::cost::Estimate`; none for jobs stored
            before estimates existed).
        finished_at:
          type:
          - integer
          - 'null'
          format: int64
        id:
          type: string
        jammed:
          type: array
          items:
            type: object
          description: 'Angles whose fabric jammed: `[{theta_deg, strain, phase}]`.'
        kind:
          type: string
        lab:
          type: string
          description: The lab that owns the job.
        label:
          type:
          - string
          - 'null'
        phi:
          type: number
          format: double
        points:
          type: integer
          format: int64
          description: Points stored.
        priority:
          type: integer
          format: int64
        progress:
          type: number
          format: double
          description: Fraction done, 0..1.
        progress_detail:
          type:
          - object
          - 'null'
          description: |-
            What the job reports beside its fraction done, as of its last heartbeat: a fit's
            `{"fit": {"starts_done", "starts", "best_chi2_dof", …}}` (docs/fit.md); absent for
            jobs that report a fraction only.
        spec:
          type: object
          description: The validated spec with every default filled in.
        spec_hash:
          type: string
        started_at:
          type:
          - integer
          - 'null'
          format: int64
        status:
          $ref: '#/components/schemas/JobStatus'
        submitted_by:
          type:
          - string
          - 'null'
          description: 'Id of the token that submitted it (none: submitted without authentication).'
        tags:
          type: array
          items:
            type: string
        wall_s:
          type:
          - number
          - 'null'
          format: double
          description: Wall and CPU seconds of the computation (last attempt).
    JobSpec:
      oneOf:
      - $ref: '#/components/schemas/GwJobSpec'
      - $ref: '#/components/schemas/DemJobSpec'
      - $ref: '#/components/schemas/ExperimentJobSpec'
      - $ref: '#/components/schemas/FitJobSpec'
      description: A job as submitted, and (after [`parse`]) with every default filled in.
      discriminator:
        propertyName: kind
        mapping:
          dem: '#/components/schemas/DemJobSpec'
          experiment: '#/components/schemas/ExperimentJobSpec'
          fit: '#/components/schemas/FitJobSpec'
          gw: '#/components/schemas/GwJobSpec'
    JobStatus:
      type: string
      description: |-
        Lifecycle: `queued → running → succeeded | failed | cancelled`; a running job asked to
        stop is `cancel_requested` until its worker stops it. An experiment has no engine: it is
        created `awaiting_data` and becomes `succeeded` once every angle's file is uploaded and
        analysed (or `cancelled` if abandoned); it is never queued.
      enum:
      - queued
      - running
      - cancel_requested
      - succeeded
      - failed
      - cancelled
      - awaiting_data
    JobView:
      allOf:
      - $ref: '#/components/schemas/JobRecord'
      - type: object
        required:
        - links
        properties:
          eta_from:
            type:
            - string
            - 'null'
            description: 'Where `eta_s` comes from: `"measured rate"` or `"estimate"`.'
          eta_s:
            type:
            - number
            - 'null'
            format: double
            description: |-
              Estimated seconds to completion: for a running job that has progressed, from its
              own measured rate (elapsed × (1 − progress) / progress); before that, from the
              estimate made at submission (`estimate.expected.wall_s`).
          links:
            $ref: '#/components/schemas/Links'
      description: A job as the API shows it.
    Kind:
      type: string
      description: Which physics answers the job.
      enum:
      - gw
      - dem
      - experiment
      - fit
    LimitBreach:
      type: object
      description: One limit an estimate passes.
      required:
      - name
      - value
      - estimated
      - unit
      - message
      properties:
        estimated:
          type: number
          format: double
          description: The estimate's figure (its worst case, `estimate.bound`).
        message:
          type: string
        name:
          type: string
          description: The limit's name (the `serve` option without `--`, with `_`).
        unit:
          type: string
        value:
          type: number
          format: double
    LimitOrigin:
      type: string
      description: Where a limit comes from.
      enum:
      - lab
      - default
    Links:
      type: object
      description: Links of a job's resources.
      required:
      - self
      - series
      - summary
      - stream
      - cancel
      properties:
        cancel:
          type: string
        self:
          type: string
        series:
          type: string
        stream:
          type: string
        summary:
          type: string
    LubricationSpec:
      type: string
      description: Which lubrication modes act.
      enum:
      - full
      - normal
    OutputSpec:
      type: object
      description: |-
        Which strains after the rotation are reported. Either a grid (`points`, `spacing`,
        `first_strain` for log spacing) over (0, strain] plus γ = 0⁺, or an explicit list.
      properties:
        first_strain:
          type:
          - number
          - 'null'
          format: double
          description: First strain of a log grid (default 1e-3, must be below `protocol.strain`).
          maximum: 1000000
          exclusiveMinimum: 0
        points:
          type:
          - integer
          - 'null'
          format: int64
          maximum: 1000000
          minimum: 1
        spacing:
          oneOf:
          - $ref: '#/components/schemas/Spacing'
          - type: 'null'
        strains:
          type:
          - array
          - 'null'
          items:
            type: number
            format: double
          maxItems: 1000000
          minItems: 1
      additionalProperties: false
    ParticleCount:
      oneOf:
      - type: integer
        description: number of particles
      - type: string
        description: 'with a tolerance: n_start, then doubled while the finite-size shift exceeds it, up to max_n'
        enum:
        - auto
    PolarGrid:
      type: object
      description: A whole map.
      required:
      - quantity
      - half
      - eta12_ss
      - rings
      - strain_max
      - value_min
      - value_max
      - sectors
      - empty
      - residual
      - ring_labels
      properties:
        empty:
          type: array
          items:
            $ref: '#/components/schemas/EmptySector'
          description: |-
            The angular ranges without data (neither computed nor following by symmetry), over the
            whole radius. Radially, rings past an angle's last point (a jam) have no sector either.
        eta12_ss:
          type: number
          format: double
          description: The normalisation (units of η0).
        half:
          $ref: '#/components/schemas/Half'
        quantity:
          $ref: '#/components/schemas/Quantity'
        residual:
          type: boolean
          description: |-
            The values are a fit's residuals (data − model)/σ, not η/η12_SS: drawn on a diverging
            scale centred on 0.
        ring_labels:
          type: array
          items:
            type: number
            format: double
          description: |-
            The strains of the labelled rings: round numbers (1, 2 or 5 × 10ᵏ apart) up to
            `strain_max`, so that a radius of 1.437 is read off rings at 0.5, 1 and 1.5.
        rings:
          type: integer
          minimum: 0
        sectors:
          type: array
          items:
            $ref: '#/components/schemas/Sector'
        strain_max:
          type: number
          format: double
          description: 'Outer radius of the map: the largest strain of any angle.'
        value_max:
          type: number
          format: double
        value_min:
          type: number
          format: double
          description: Smallest and largest sector value.
    Preshear:
      oneOf:
      - type: string
        description: the exact steady state of shear along e1
        enum:
        - steady
      - type: object
        description: shear this strain along e1 from rest
        required:
        - strain
        properties:
          strain:
            type: number
        additionalProperties: false
    PreshearLimit:
      type: object
      description: One limit of the lab's stored preshear states.
      required:
      - value
      - origin
      properties:
        origin:
          $ref: '#/components/schemas/LimitOrigin'
        value:
          type: integer
          format: int64
    PreshearLimitsView:
      type: object
      description: |-
        The lab's limits: states beyond `max_bytes` (least recently used first) or unused for
        longer than `max_age_s` are evicted.
      required:
      - max_bytes
      - max_age_s
      properties:
        max_age_s:
          $ref: '#/components/schemas/PreshearLimit'
        max_bytes:
          $ref: '#/components/schemas/PreshearLimit'
    PreshearSeries:
      type: object
      description: |-
        The preshear as a series, for judging whether it reached steady state: η12 against the
        preshear strain (mean over replicas, with its standard error over them when there are
        several), η12_SS and the strain window it is the mean of (the last quarter).
      required:
      - strain
      - eta12
      - eta12_err
      - eta12_ss
      - window
      - replicas
      properties:
        eta12:
          type: array
          items:
            type: number
            format: double
          description: η12 at each output, mean over replicas.
        eta12_err:
          type: array
          items:
            type:
            - number
            - 'null'
            format: double
          description: Standard error of that mean over replicas (none with one replica).
        eta12_ss:
          type: number
          format: double
          description: 'η12_SS: the mean of `eta12` over `window` (of each replica, then over replicas).'
        replicas:
          type: integer
          description: Replicas the series is the mean of.
          minimum: 0
        strain:
          type: array
          items:
            type: number
            format: double
          description: Preshear strain of each output.
        window:
          type: array
          items:
            type: number
            format: double
          description: First and last preshear strain of the outputs η12_SS is the mean of.
    PreshearState:
      type: object
      description: A stored state, as listed (without its data).
      required:
      - state_hash
      - engine_version
      - made_by_job
      - replica
      - steps
      - particles
      - bytes
      - created_at
      - last_used_at
      - uses
      properties:
        bytes:
          type: integer
          format: int64
        created_at:
          type: integer
          format: int64
          description: Unix milliseconds.
        engine_version:
          type: integer
          format: int64
        last_used_at:
          type: integer
          format: int64
        made_by_job:
          type: string
        particles:
          type: integer
          format: int64
          description: N, particles per replica.
        phi:
          type:
          - number
          - 'null'
          format: double
          description: |-
            φ, the preshear strain and the making job's `dem.seed` (the packing's seed is seed +
            replica; none for a `dem.initial` file). None for states kept before they were
            recorded (migration 0013).
        preshear_strain:
          type:
          - number
          - 'null'
          format: double
        replica:
          type: integer
          format: int64
          description: The replica index in the making job.
        seed:
          type:
          - integer
          - 'null'
          format: int64
        state_hash:
          type: string
          description: 'Its key: the content hash of what determines it (`job::reuse`).'
        steps:
          type: integer
          format: int64
        uses:
          type: integer
          format: int64
    PreshearStateList:
      type: object
      description: A lab's stored preshear states, most recently used first.
      required:
      - lab
      - limits
      - bytes
      - states
      properties:
        bytes:
          type: integer
          format: int64
          description: Bytes the states take.
        lab:
          type: string
        limits:
          $ref: '#/components/schemas/PreshearLimitsView'
        states:
          type: array
          items:
            $ref: '#/components/schemas/PreshearState'
    Preview:
      type: object
      description: How a file was read, and what the conversion makes of it.
      required:
      - accepted
      - columns
      - blocks
      - rows
      - first_rows
      - angles
      - choices
      - problems
      - more_problems
      properties:
        accepted:
          type: boolean
          description: The upload would be accepted as it is.
        angles:
          type: array
          items:
            type: object
          description: What the conversion derived per angle (when accepted).
        blocks:
          type: array
          items:
            $ref: '#/components/schemas/PreviewBlock'
          description: |-
            Every block with its name, columns, units and first rows, and what the conversion
            makes of it.
        choices:
          type: array
          items:
            type: string
          description: |-
            Every choice made (which column is which channel, which block is the preshear, the
            rotation time).
        columns:
          type: array
          items:
            type: object
          description: |-
            Each column: name, unit (and where it was written), field, role (channel, raw,
            label), channel and where that came from, factor to SI, cells that are not numbers.
        decimal:
          oneOf:
          - $ref: '#/components/schemas/Decimal'
          - type: 'null'
        delimiter:
          type:
          - string
          - 'null'
        encoding:
          oneOf:
          - $ref: '#/components/schemas/Encoding'
          - type: 'null'
        first_rows:
          type: array
          items:
            $ref: '#/components/schemas/PreviewRow'
          description: The first rows of each block (at most 5 each, 20 in all).
        format:
          oneOf:
          - $ref: '#/components/schemas/Format'
          - type: 'null'
        label_column:
          type:
          - string
          - 'null'
          description: The header cell of the label column, when the rows have one.
        more_problems:
          type: integer
          description: Problems beyond those listed.
          minimum: 0
        problems:
          type: array
          items:
            $ref: '#/components/schemas/PreviewProblem'
        rows:
          type: integer
          minimum: 0
        series:
          oneOf:
          - $ref: '#/components/schemas/PreviewSeries'
            description: |-
              The file's force (or stress, rate, viscosity, torque) channels against its time, for a
              plot before storing; null when the file has no time channel or none of those.
          - type: 'null'
    PreviewBlock:
      type: object
      description: 'A block (step, test, interval, action) of the file: its own table.'
      required:
      - number
      - line
      - rows
      - meta
      - columns
      - first_rows
      - used
      - conversion
      properties:
        columns:
          type: array
          items:
            $ref: '#/components/schemas/PreviewColumn'
        conversion:
          type: string
          description: What the conversion makes of it, in words.
        first_rows:
          type: array
          items:
            $ref: '#/components/schemas/PreviewBlockRow'
          description: Its first rows (at most 5).
        line:
          type: integer
          description: 'Its first line (the header row; a block a step column starts: its first row).'
          minimum: 0
        meta:
          type: array
          items:
            type: array
            items:
              type: string
          description: Metadata lines before its header, as (key, value).
        name:
          type:
          - string
          - 'null'
          description: The step, test, interval or action as the file writes it.
        number:
          type: integer
          description: 1-based, in the file.
          minimum: 0
        rows:
          type: integer
          minimum: 0
        units_line:
          type:
          - integer
          - 'null'
          minimum: 0
        used:
          type: boolean
          description: The conversion reads it.
    PreviewBlockRow:
      type: object
      description: |-
        A first row of a block: its fields as written, the numbers read (null: empty, text, or
        the label column).
      required:
      - line
      - fields
      - values
      properties:
        fields:
          type: array
          items:
            type: string
        line:
          type: integer
          minimum: 0
        values:
          type: array
          items:
            type:
            - number
            - 'null'
            format: double
    PreviewChannelSeries:
      type: object
      description: One channel of [`PreviewSeries`].
      required:
      - channel
      - column
      - unit
      - values
      properties:
        channel:
          type: string
          description: '`F_parallel`, `F_perp`, `Fx`, `Fz`, `shear_stress`, `shear_rate`, `viscosity`, `torque`.'
        column:
          type: string
          description: The column's name as written.
        unit:
          type: string
          description: 'SI unit of the values: `N`, `Pa`, `1/s`, `Pa·s`, `N·m`.'
        values:
          type: array
          items:
            type:
            - number
            - 'null'
            format: double
          description: 'Null: the cell is empty or not a number.'
    PreviewColumn:
      type: object
      description: A column of a block as the file has it and as it was taken.
      required:
      - name
      - field
      - role
      properties:
        channel:
          type:
          - string
          - 'null'
        field:
          type: integer
          description: Field on the line, 1-based.
          minimum: 0
        meaning:
          type:
          - string
          - 'null'
          description: The vendor's meaning row under it (RheoCompass), if any.
        name:
          type: string
          description: As written (without its unit).
        role:
          type: string
          description: '`label` (not data), `channel` (a channel by its name or the mapping) or `raw`.'
        unit:
          type:
          - string
          - 'null'
          description: 'As written, without brackets; null: the file gives none.'
    PreviewProblem:
      type: object
      description: One problem as the preview shows it.
      required:
      - kind
      - message
      properties:
        column:
          type:
          - integer
          - 'null'
          minimum: 0
        field:
          type:
          - string
          - 'null'
        kind:
          type: string
          description: '`syntax`, `column`, `unit`, `value`, `order`, `ambiguous`, `protocol`, ...'
        line:
          type:
          - integer
          - 'null'
          minimum: 0
        message:
          type: string
    PreviewRow:
      type: object
      description: A first row as the file has it and as it was read.
      required:
      - line
      - block
      - cells
      - values
      properties:
        block:
          type: integer
          description: 1-based.
          minimum: 0
        cells:
          type: array
          items:
            type: string
          description: The fields as written.
        line:
          type: integer
          minimum: 0
        values:
          type: array
          items:
            type:
            - number
            - 'null'
            format: double
          description: 'The numbers read from them (null: not a number, or the label column).'
    PreviewSeries:
      type: object
      description: |-
        A file's channels against time as read, in SI units, evenly thinned to at most
        [`PREVIEW_SERIES_ROWS`] rows (the last row always kept).
      required:
      - rows
      - every
      - time_s
      - block
      - channels
      properties:
        block:
          type: array
          items:
            type: integer
            minimum: 0
          description: The block (1-based, as in `blocks`) of each row.
        channels:
          type: array
          items:
            $ref: '#/components/schemas/PreviewChannelSeries'
        every:
          type: integer
          description: Every `every`-th of them is here.
          minimum: 0
        rows:
          type: integer
          description: Rows of the file with a time.
          minimum: 0
        time_s:
          type: array
          items:
            type: number
            format: double
          description: Time, s, on the file's clock (a step clock restarts at each block).
    Problem:
      type: object
      description: Problem details.
      required:
      - type
      - title
      - status
      - detail
      properties:
        detail:
          type: string
        errors:
          type: array
          items:
            $ref: '#/components/schemas/ProblemField'
        estimate:
          type:
          - object
          - 'null'
          description: |-
            A job refused for its cost: the estimate (`job::cost::Estimate`, as in the 201
            response) and the limit it passed (`{name, value, estimated, unit}`).
        limit:
          type:
          - object
          - 'null'
        quota:
          oneOf:
          - $ref: '#/components/schemas/QuotaFigures'
            description: |-
              A storage quota's figures (507): which quota, what the lab holds, what the request
              asked for, the limit.
          - type: 'null'
        status:
          type: integer
          format: int32
          minimum: 0
        title:
          type: string
        type:
          type: string
    ProblemField:
      type: object
      description: One offending field.
      required:
      - field
      - message
      properties:
        column:
          type:
          - integer
          - 'null'
          minimum: 0
        field:
          type: string
          description: Field path, e.g. `protocol.theta_deg[3]`, or the query parameter's name.
        line:
          type:
          - integer
          - 'null'
          description: Line and column (field number) in an uploaded file, 1-based, when the error has a place.
          minimum: 0
        message:
          type: string
    Program:
      type: object
      description: One plate path, run from the job's preshear state.
      required:
      - segments
      properties:
        label:
          type:
          - string
          - 'null'
          description: Free text shown with the program's curves.
          maxLength: 500
          pattern: ^[^\u0000-\u001f\u007f-\u009f]*$
        segments:
          type: array
          items:
            oneOf:
            - type: object
              description: The plate's velocity held along `direction_deg` for `strain`.
              required:
              - shear
              properties:
                shear:
                  $ref: '#/components/schemas/Directed'
                  description: The plate's velocity held along `direction_deg` for `strain`.
            - type: object
              description: |-
                The velocity's direction turning linearly with strain from `from_deg` to `to_deg`
                (arcs, circles, spirals of the plate) at a constant shear rate.
              required:
              - turn
              properties:
                turn:
                  $ref: '#/components/schemas/Turn'
                  description: |-
                    The velocity's direction turning linearly with strain from `from_deg` to `to_deg`
                    (arcs, circles, spirals of the plate) at a constant shear rate.
            - type: object
              description: |-
                Force control: the traction on the plate held along `direction_deg`; the velocity's
                direction ψ is whatever puts the traction there, and is an output.
              required:
              - force
              properties:
                force:
                  $ref: '#/components/schemas/Directed'
                  description: |-
                    Force control: the traction on the plate held along `direction_deg`; the velocity's
                    direction ψ is whatever puts the traction there, and is an output.
            - type: object
              description: |-
                GW only: any traceless velocity gradient `L_ab = ∂u_a/∂x_b` (lab frame), its strain
                measured with the rate √(2 E:E).
              required:
              - flow
              properties:
                flow:
                  $ref: '#/components/schemas/GeneralFlow'
                  description: |-
                    GW only: any traceless velocity gradient `L_ab = ∂u_a/∂x_b` (lab frame), its strain
                    measured with the rate √(2 E:E).
            description: One stretch of a program.
          description: Run in this order; each starts from the state the one before left.
          maxItems: 256
          minItems: 1
      additionalProperties: false
    Protocol:
      type: object
      description: |-
        The shear-rotation protocol: preshear along e1, then rotate the flow direction by θ about
        the gradient axis e2 and keep shearing.
      properties:
        mirror:
          type:
          - boolean
          - 'null'
          description: |-
            Derive −θ from θ by the mirror symmetry where a job asks for both (GW and DEM; on
            unless `false`, [`reuse`]). Stored only as `false`.
        preshear:
          oneOf:
          - type: string
            description: the exact steady state of shear along e1
            enum:
            - steady
          - type: object
            description: shear this strain along e1 from rest
            required:
            - strain
            properties:
              strain:
                type: number
                maximum: 1000000
                minimum: 0
            additionalProperties: false
        programs:
          type:
          - array
          - 'null'
          items:
            $ref: '#/components/schemas/Program'
          description: |-
            Flow programs, each run from the same preshear state (instead of `theta_deg` and
            `strain`; [`program`], docs/programs.md).
          maxItems: 64
          minItems: 1
        rate:
          type:
          - number
          - 'null'
          format: double
          description: Shear rate in 1/s; models are rate independent, experiments need it.
          maximum: 1000000000
          exclusiveMinimum: 0
        strain:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Strain accumulated after the rotation (with `theta_deg`; a program's segments carry
            their own strains).
          maximum: 1000000
          exclusiveMinimum: 0
        theta_deg:
          oneOf:
          - type: number
            maximum: 180
            minimum: -180
          - type: array
            items:
              type: number
              maximum: 180
              minimum: -180
            maxItems: 3601
            minItems: 1
          description: Rotation angles in degrees, each applied to the same preshear state; or `programs`.
      additionalProperties: false
    ProvenanceView:
      type: object
      required:
      - job_id
      - kind
      - spec_hash
      - spec
      - engine
      - runs
      - created_at
      - served_by
      - lab
      - uploads
      - slurm
      properties:
        accuracy:
          type:
          - object
          - 'null'
          description: How accurate the result is, as the engine reported it (once finished).
        cpu_s:
          type:
          - number
          - 'null'
          format: double
        created_at:
          type: integer
          format: int64
          description: Unix milliseconds.
        engine:
          type: object
          description: Engine constants not in the spec (solver tolerances, regularisations, …).
        finished_at:
          type:
          - integer
          - 'null'
          format: int64
        job_id:
          type: string
        kind:
          type: string
        lab:
          type: string
          description: |-
            The lab owning the job and the id of the token that submitted it (none: submitted
            without authentication).
        runs:
          type: array
          items:
            $ref: '#/components/schemas/RunRecord'
          description: Every attempt, in order (a job re-run after a crash has several).
        served_by:
          $ref: '#/components/schemas/Software'
          description: The server answering this request.
        slurm:
          type: array
          items:
            $ref: '#/components/schemas/SlurmTask'
          description: |-
            Simulations run by the Slurm executor: every array task submitted, per track and
            attempt, with its Slurm array job id and index, node, state and times (a lost task's
            resubmission is a new attempt); empty for jobs run by the local workers.
        spec:
          type: object
          description: The validated spec, every default filled in.
        spec_hash:
          type: string
        submitted_by:
          type:
          - string
          - 'null'
        uploads:
          type: array
          items:
            $ref: '#/components/schemas/UploadRecord'
          description: |-
            Experiments: every uploaded file with its SHA-256, size and conversion provenance
            (formats, units, every constant); empty for models and simulations.
        wall_s:
          type:
          - number
          - 'null'
          format: double
          description: Wall and CPU seconds of the last attempt's computation.
    Quantity:
      type: string
      description: Which viscosity a map shows.
      enum:
      - eta12
      - eta32
    QuotaFigures:
      type: object
      description: The figures of a storage quota a request would pass.
      required:
      - quota
      - used
      - asked
      - limit
      properties:
        asked:
          type: integer
          format: int64
          description: What the request adds.
        limit:
          type: integer
          format: int64
        quota:
          type: string
          description: '`max_points` or `max_upload_bytes`.'
        used:
          type: integer
          format: int64
          description: |-
            What the lab holds (points: stored, and still to come from its queued and running
            jobs; upload bytes: stored files).
    RunRecord:
      type: object
      description: One attempt at a job.
      required:
      - attempt
      - owner
      - host
      - version
      - git_commit
      - started_at
      properties:
        attempt:
          type: integer
          format: int64
        cpu_s:
          type:
          - number
          - 'null'
          format: double
        ended_at:
          type:
          - integer
          - 'null'
          format: int64
        git_commit:
          type: string
        host:
          type: string
        outcome:
          type:
          - string
          - 'null'
          description: |-
            succeeded | failed | cancelled | released | lease_lost | store_failed; none while running
            (or if the server died).
        owner:
          type: string
        started_at:
          type: integer
          format: int64
          description: Unix milliseconds.
        version:
          type: string
        wall_s:
          type:
          - number
          - 'null'
          format: double
    Sample:
      type: object
      description: The suspension.
      required:
      - eta0_pa_s
      properties:
        eta0_pa_s:
          type: number
          format: double
          description: 'Viscosity of the suspending fluid η0, Pa·s: viscosities are reported relative to it.'
          maximum: 1000000000
          exclusiveMinimum: 0
        fluid:
          type:
          - string
          - 'null'
          maxLength: 500
        particle_diameter_m:
          type:
          - number
          - 'null'
          format: double
          maximum: 0.1
          exclusiveMinimum: 0
        temperature_c:
          type:
          - number
          - 'null'
          format: double
          maximum: 1000
          minimum: -273.15
      additionalProperties: false
    Scope:
      type: string
      description: What a token may do. Each scope includes the ones before it.
      enum:
      - read
      - write
      - admin
    Sector:
      type: object
      description: One coloured cell of the map.
      required:
      - theta_from_deg
      - theta_to_deg
      - theta_deg
      - strain_from
      - strain_to
      - value
      - mirrored
      properties:
        mirrored:
          type: boolean
          description: Filled by symmetry from the computed angle −θ.
        strain_from:
          type: number
          format: double
          description: Radial extent in strain units.
        strain_to:
          type: number
          format: double
        theta_deg:
          type: number
          format: double
          description: The angle this sector shows.
        theta_from_deg:
          type: number
          format: double
          description: Angular extent in degrees (from < to; may pass ±180 in a full disc).
        theta_to_deg:
          type: number
          format: double
        value:
          type: number
          format: double
          description: Value divided by η12_SS.
    Segment:
      oneOf:
      - type: object
        description: The plate's velocity held along `direction_deg` for `strain`.
        required:
        - shear
        properties:
          shear:
            $ref: '#/components/schemas/Directed'
            description: The plate's velocity held along `direction_deg` for `strain`.
      - type: object
        description: |-
          The velocity's direction turning linearly with strain from `from_deg` to `to_deg`
          (arcs, circles, spirals of the plate) at a constant shear rate.
        required:
        - turn
        properties:
          turn:
            $ref: '#/components/schemas/Turn'
            description: |-
              The velocity's direction turning linearly with strain from `from_deg` to `to_deg`
              (arcs, circles, spirals of the plate) at a constant shear rate.
      - type: object
        description: |-
          Force control: the traction on the plate held along `direction_deg`; the velocity's
          direction ψ is whatever puts the traction there, and is an output.
        required:
        - force
        properties:
          force:
            $ref: '#/components/schemas/Directed'
            description: |-
              Force control: the traction on the plate held along `direction_deg`; the velocity's
              direction ψ is whatever puts the traction there, and is an output.
      - type: object
        description: |-
          GW only: any traceless velocity gradient `L_ab = ∂u_a/∂x_b` (lab frame), its strain
          measured with the rate √(2 E:E).
        required:
        - flow
        properties:
          flow:
            $ref: '#/components/schemas/GeneralFlow'
            description: |-
              GW only: any traceless velocity gradient `L_ab = ∂u_a/∂x_b` (lab frame), its strain
              measured with the rate √(2 E:E).
      description: One stretch of a program.
    Sensor:
      type: object
      description: A six-axis force/torque sensor's calibration, for files of its raw voltages.
      required:
      - stage_x
      - stage_z
      properties:
        amplifier_gain:
          type: number
          format: double
          description: 'The amplifier''s gain between the sensor and the recorder (1: none).'
        calibration:
          type:
          - array
          - 'null'
          items:
            type: array
            items:
              type: number
              format: double
          description: |-
            The calibration matrix C, 6 rows of 6: (Fx, Fy, Fz in N; Tx, Ty, Tz in N·m) per volt
            at the sensor's output (per mV/V with `excitation_v`). Either this or `channels`.
        channels:
          type:
          - array
          - 'null'
          items:
            $ref: '#/components/schemas/ChannelGain'
          description: |-
            A gain and an offset per voltage column instead of a matrix (a sensor calibrated
            axis by axis, no cross-talk): component k = gain_k · (V_k − V0_k) + offset_k, in the
            order Fx, Fy, Fz, Tx, Ty, Tz.
        excitation_v:
          type:
          - number
          - 'null'
          format: double
          description: |-
            The bridge's excitation voltage, V: the calibration is then per mV/V of the bridge's
            output ratio (N per mV/V, as strain-gauge load cells are calibrated), and a recorded
            voltage V is 1000 · V / (amplifier_gain · excitation_v) mV/V.
        sample_rate_hz:
          type:
          - number
          - 'null'
          format: double
          description: |-
            Samples per second, for a file without a time column in seconds: the time is then
            the sample number over the rate (the rate of the file's preamble, `Sample rate: 100
            Hz`, when this is not given).
        stage_x:
          type: string
          description: |-
            The sensor's force axis along the stage x axis (the preshear direction e1), with its
            sign: `Fx`, `-Fy`, ...
        stage_z:
          type: string
          description: The sensor's force axis along the stage z axis (the preshear's vorticity e3).
        voltage_columns:
          type: array
          items:
            type: string
          description: The file's six voltage columns, in the order of the matrix's columns.
        zero:
          $ref: '#/components/schemas/Zero'
          description: 'The voltages of the unloaded sensor (default: zero volts).'
      additionalProperties: false
    SeriesColumn:
      type: object
      description: A column of [`UploadSeriesJson`].
      required:
      - name
      - unit
      properties:
        name:
          type: string
        unit:
          type: string
    SlurmTask:
      type: object
      description: One array task of a cluster job (one attempt at one track).
      required:
      - track
      - attempt
      - submission
      - array_task_id
      - state
      - submitted_at
      properties:
        array_job_id:
          type:
          - string
          - 'null'
          description: Slurm's array job id (none while being submitted), and the task's index in it.
        array_task_id:
          type: integer
          format: int64
        attempt:
          type: integer
          format: int64
        ended_at:
          type:
          - integer
          - 'null'
          format: int64
        node:
          type:
          - string
          - 'null'
        reason:
          type:
          - string
          - 'null'
          description: Slurm's pending reason, or why the task ended.
        started_at:
          type:
          - integer
          - 'null'
          format: int64
        state:
          type: string
          description: submitting | pending | running | completed | failed | lost | cancelled | superseded
        submission:
          type: string
          description: The sbatch call it came from (its `--comment`).
        submitted_at:
          type: integer
          format: int64
          description: Unix milliseconds.
        track:
          type: string
    Software:
      type: object
      description: The software that computed a result.
      required:
      - name
      - version
      - git_commit
      properties:
        git_commit:
          type: string
          description: |-
            Commit the binary was built from (`-dirty`: with uncommitted changes; `unknown`
            outside a git checkout unless `SHEARLAB_GIT_COMMIT` was set at build).
        name:
          type: string
        version:
          type: string
    Spacing:
      type: string
      enum:
      - linear
      - log
    Stiffness:
      oneOf:
      - type: number
        description: fixed stiffness, units F0/a
      - type: string
        description: tuned during the run towards a 5 % overlap
        enum:
        - auto
    SummaryView:
      type: object
      required:
      - job_id
      - summary
      - accuracy
      - timing
      properties:
        accuracy:
          type: object
          description: How accurate the result is.
        job_id:
          type: string
        summary:
          type: object
          description: Features of the series (analysis::Summary).
        timing:
          type: object
          description: How fast it was obtained.
    ThetaList:
      oneOf:
      - type: number
      - type: array
        items:
          type: number
      description: rotation angle(s) in degrees
    TokenLimits:
      type: object
      description: Per-token limits (stored with the token).
      required:
      - rate_per_minute
      - max_active_jobs
      - upload_bytes_per_day
      properties:
        max_active_jobs:
          type: integer
          format: int64
          description: Jobs submitted by the token that may be queued or running at once.
        rate_per_minute:
          type: integer
          format: int64
          description: Requests per minute (a bucket of this size refilled continuously).
        upload_bytes_per_day:
          type: integer
          format: int64
          description: Bytes of experiment files the token may upload in any 24 hours.
    TokenList:
      type: object
      required:
      - tokens
      properties:
        tokens:
          type: array
          items:
            $ref: '#/components/schemas/TokenRecord'
    TokenRecord:
      type: object
      description: A token as stored (never its secret).
      required:
      - id
      - lab
      - scope
      - created_at
      - limits
      - root_id
      properties:
        created_at:
          type: integer
          format: int64
          description: Unix milliseconds.
        expires_at:
          type:
          - integer
          - 'null'
          format: int64
        id:
          type: string
          description: The public part (`shl_<id>_…`).
        lab:
          type: string
        label:
          type:
          - string
          - 'null'
        limits:
          $ref: '#/components/schemas/TokenLimits'
        parent_id:
          type:
          - string
          - 'null'
          description: 'The token that made this one through the API (none: made by `shearlab admin`).'
        revoked_at:
          type:
          - integer
          - 'null'
          format: int64
        root_id:
          type: string
          description: |-
            The first ancestor, made by `shearlab admin` (itself for such a token): its limits
            are the budget of the whole family.
        scope:
          $ref: '#/components/schemas/Scope'
    TokenRequest:
      type: object
      description: A token to create in the caller's lab.
      required:
      - scope
      properties:
        expires_days:
          type:
          - number
          - 'null'
          format: double
          description: Days until it expires (fractions allowed); never if absent.
        label:
          type:
          - string
          - 'null'
        max_active_jobs:
          type:
          - integer
          - 'null'
          format: int64
        rate_per_minute:
          type:
          - integer
          - 'null'
          format: int64
          description: |-
            Limits, at most the creating token's; the creating token's if absent (in the
            single-user mode: 600 requests per minute, 100 active jobs, 1 GiB of uploads per 24 h).
            The new token expires no later than the creating one.
        scope:
          $ref: '#/components/schemas/Scope'
          description: At most the caller's own scope.
        upload_bytes_per_day:
          type:
          - integer
          - 'null'
          format: int64
      additionalProperties: false
    TrajectoryView:
      type: object
      description: The stage programme of every angle of an experiment (or the one asked).
      required:
      - job_id
      - gap_m
      - stroke_m
      - rate_per_s
      - units
      - angles
      properties:
        angles:
          type: array
          items:
            type: object
          description: A θ experiment's angles (empty for a program experiment).
        gap_m:
          type: number
          format: double
        job_id:
          type: string
        programs:
          type:
          - array
          - 'null'
          items:
            type: object
          description: |-
            A program experiment's programs (absent for a θ experiment): each one's samples with
            its segment, ψ, the force's direction under force control and the positions, `null`
            where the force, not the path, is held (docs/programs.md).
        rate_per_s:
          type: number
          format: double
        stroke_m:
          type: number
          format: double
        units:
          type: object
          description: Units of the sampled columns.
    Turn:
      type: object
      description: A direction turning linearly with strain.
      required:
      - from_deg
      - to_deg
      - strain
      properties:
        from_deg:
          type: number
          format: double
          maximum: 36000
          minimum: -36000
        strain:
          type: number
          format: double
          maximum: 1000000
          exclusiveMinimum: 0
        to_deg:
          type: number
          format: double
          maximum: 36000
          minimum: -36000
      additionalProperties: false
    UploadList:
      type: object
      required:
      - uploads
      properties:
        uploads:
          type: array
          items:
            $ref: '#/components/schemas/UploadRecord'
    UploadRecord:
      type: object
      description: An upload as stored (without its bytes).
      required:
      - id
      - job_id
      - created_at
      - sha256
      - bytes
      - thetas
      - seq_first
      - seq_last
      - provenance
      properties:
        bytes:
          type: integer
          format: int64
        created_at:
          type: integer
          format: int64
          description: Unix milliseconds.
        file_name:
          type:
          - string
          - 'null'
        id:
          type: string
        job_id:
          type: string
        provenance:
          type: object
          description: |-
            Format, encoding, decimal separator, columns and units, every conversion constant,
            and what was derived per angle (η12_SS, noise).
        seq_first:
          type: integer
          format: int64
          description: Its points are seq_first..=seq_last of the job's series.
        seq_last:
          type: integer
          format: int64
        sha256:
          type: string
          description: SHA-256 (hex) of the bytes as received.
        thetas:
          type: array
          items:
            type: number
            format: double
    UploadSeriesJson:
      type: object
      description: |-
        The JSON form of an upload's series (`format=json`), as [`get_upload_series`] streams
        it: the document's schema of it.
      required:
      - job_id
      - upload_id
      - columns
      - rows
      properties:
        columns:
          type: array
          items:
            $ref: '#/components/schemas/SeriesColumn'
          description: Each column's name and unit (`raw:<name>` for a raw channel, in its file's unit).
        job_id:
          type: string
        rows:
          type: array
          items:
            type: array
            items:
              type:
              - number
              - 'null'
              format: double
          description: One row per point, the columns' values in order (`null` where a channel has none).
        upload_id:
          type: string
    UploadView:
      type: object
      description: An accepted upload.
      required:
      - upload
      - job
      properties:
        job:
          $ref: '#/components/schemas/JobView'
          description: The job after the upload (progress, status).
        upload:
          $ref: '#/components/schemas/UploadRecord'
    WhoAmI:
      type: object
      description: The caller of a request.
      required:
      - auth
      - lab
      - scope
      properties:
        auth:
          type: string
          description: '`none` (single user, loopback only) or `token`.'
        lab:
          type: string
        scope:
          $ref: '#/components/schemas/Scope'
        token:
          oneOf:
          - $ref: '#/components/schemas/TokenRecord'
            description: The token used (none in the single-user mode).
          - type: 'null'
    Work:
      type: object
      description: The work of one scenario (expected or worst case).
      required:
      - particles
      - replicas
      - tracks
      - steps
      - particle_steps
      - particle_strain
      - cpu_hours
      - memory_bytes
      - wall_s
      - wall_s_busy
      properties:
        cluster_core_hours:
          type:
          - number
          - 'null'
          format: double
        cluster_wall_s:
          type:
          - number
          - 'null'
          format: double
          description: |-
            On the Slurm cluster (executor slurm only), seconds, and the core-hours billed
            (cpus-per-task × the tasks' time).
        cpu_hours:
          type: number
          format: double
          description: CPU time over every core, hours.
        memory_bytes:
          type: number
          format: double
          description: Peak memory of the replicas held at once, bytes.
        particle_steps:
          type: number
          format: double
          description: Σ particles × steps.
        particle_strain:
          type: number
          format: double
          description: Σ particles × strain (the unit of `serve --max-job-particle-strain`).
        particles:
          type: array
          items:
            type: integer
            minimum: 0
          description: Particle counts run, in order (one unless `dem.n` is `"auto"`; empty for models).
        replicas:
          type: integer
          format: int32
          description: Replicas per size.
          minimum: 0
        steps:
          type: number
          format: double
          description: Time steps over every track.
        tracks:
          type: integer
          description: Tracks simulated (preshears and branches, over every size).
          minimum: 0
        wall_s:
          type: number
          format: double
          description: On this server, the job alone on every core, seconds.
        wall_s_busy:
          type: number
          format: double
          description: On this server with every worker busy (about cores/workers cores for this job).
    Zero:
      oneOf:
      - type: object
        description: The six offsets, in volts as recorded.
        required:
        - volts
        properties:
          volts:
            type: array
            items:
              type: number
              format: double
            description: The six offsets, in volts as recorded.
      - type: object
        description: |-
          The mean of the rows recorded before this time (s, on the file's clock), the sensor
          unloaded; those rows are the zero, not data.
        required:
        - before_s
        properties:
          before_s:
            type: number
            format: double
            description: |-
              The mean of the rows recorded before this time (s, on the file's clock), the sensor
              unloaded; those rows are the zero, not data.
      description: The zero of the voltages.
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
    cookie:
      type: apiKey
      in: cookie
      name: shearlab_token
      description: The dashboard's token; accepted for GET and HEAD only
tags:
- name: jobs
- name: experiments
- name: streams
- name: figures
- name: access
- name: service
