openapi: 3.1.0
info:
  title: shearlab
  description: 'Rheology of dense suspensions under shear rotation: jobs, series, live streams.'
  license:
    name: ''
  version: 0.1.0
paths:
  /api/v1/events:
    get:
      tags:
      - streams
      summary: 'Status changes of all jobs, as server-sent events (`event: job`, data a JobEvent).'
      operationId: events
      responses:
        '200':
          description: text/event-stream of JobEvent
          content:
            text/event-stream:
              schema:
                $ref: '#/components/schemas/JobEvent'
  /api/v1/jobs:
    get:
      tags:
      - jobs
      summary: List jobs, newest first, with cursor pagination.
      operationId: list_jobs
      parameters:
      - name: kind
        in: query
        description: gw
        required: false
        schema:
          type: string
      - name: status
        in: query
        required: false
        schema:
          $ref: '#/components/schemas/JobStatus'
      - name: phi
        in: query
        required: false
        schema:
          type: number
          format: double
      - name: tag
        in: query
        required: false
        schema:
          type: string
      - name: limit
        in: query
        description: 1..=500, default 50
        required: false
        schema:
          type: integer
          format: int64
      - name: cursor
        in: query
        description: next_cursor of the previous page
        required: false
        schema:
          type: string
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobList'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
    post:
      tags:
      - jobs
      summary: Submit a job.
      operationId: create_job
      parameters:
      - name: dedup
        in: query
        description: Return an existing job with the same content hash instead of creating one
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
        required: true
      responses:
        '200':
          description: An identical job exists (dedup=true)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
        '201':
          description: Created (stored before this answer)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
        '400':
          description: Malformed JSON or parameter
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
        '422':
          description: The job breaks a rule; `errors` names the fields
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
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
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
    delete:
      tags:
      - jobs
      summary: Delete a finished job and its series.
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
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: Not finished
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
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
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobView'
        '404':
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
  /api/v1/jobs/{id}/figures/{name}:
    get:
      tags:
      - figures
      summary: |-
        A figure as SVG: `polar-eta12`, `polar-eta32` (sector maps, `rings`), `eta12`, `eta32`
        (against strain, one line per θ; full resolution unless `max_points`), `features`
        (η12_min/η12_SS and η32(0⁺)/η12_SS against θ) and `harmonics` (of η32 against strain).
      operationId: get_figure
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      - name: name
        in: path
        description: polar-eta12.svg, polar-eta32.svg, eta12.svg, eta32.svg, features.svg or harmonics.svg
        required: true
        schema:
          type: string
      - name: max_points
        in: query
        description: Downsample line figures (each angle an equal share); omit for full resolution
        required: false
        schema:
          type: integer
          format: int64
      - name: rings
        in: query
        description: Strain rings of polar maps, 1..=400, default 40
        required: false
        schema:
          type: integer
          format: int64
      responses:
        '200':
          description: The figure
          content:
            image/svg+xml: {}
        '400':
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
        '409':
          description: The figure needs the summary, which the job has not got yet
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/jobs/{id}/polar:
    get:
      tags:
      - figures
      summary: |-
        The polar sector grid of η12 or η32 over (γ, θ), normalised by η12_SS, with angles the
        job did not compute filled by the symmetries η12(−θ) = η12(θ), η32(−θ) = −η32(θ).
      operationId: get_polar
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      - name: quantity
        in: query
        description: eta12 (default) or eta32
        required: false
        schema:
          type: string
      - name: half
        in: query
        description: full (default), upper (θ in [0, 180]) or lower (θ in [-180, 0])
        required: false
        schema:
          type: string
      - name: rings
        in: query
        description: Equal strain rings, 1..=400, default 40
        required: false
        schema:
          type: integer
          format: int64
      - name: strain_max
        in: query
        description: Outer radius in strain (at most the data's; to put two sources on one strain axis)
        required: false
        schema:
          type: number
          format: double
      responses:
        '200':
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PolarGrid'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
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
  /api/v1/jobs/{id}/series:
    get:
      tags:
      - jobs
      summary: |-
        A job's points, streamed row by row (never built whole in memory): CSV with the columns
        of `shearlab run`, or JSON `{job_id, columns: [{name, unit}], rows: [[...]]}`.
      operationId: get_series
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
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
      - name: format
        in: query
        description: csv (default) or json
        required: false
        schema:
          type: string
      responses:
        '200':
          description: The series
          content:
            text/csv: {}
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /api/v1/jobs/{id}/stream:
    get:
      tags:
      - streams
      summary: Stream a job's points over a WebSocket (message format in the module documentation).
      operationId: stream_job
      parameters:
      - name: id
        in: path
        required: true
        schema:
          type: string
      - name: after_seq
        in: query
        description: Replay stored points after this sequence number first
        required: false
        schema:
          type: integer
          format: int64
      responses:
        '101':
          description: 'WebSocket: points, lagged and status messages'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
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
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SummaryView'
        '404':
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
  /healthz:
    get:
      tags:
      - service
      summary: Liveness and database reachability.
      operationId: healthz
      responses:
        '200':
          description: ok
        '503':
          description: database unreachable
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
components:
  schemas:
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
    DemParams:
      type: object
      description: |-
        Particle-simulation parameters (see `../shared/docs/dem-method.md`; defaults are the
        paper-like values of its summary table).
      properties:
        compat:
          oneOf:
          - $ref: '#/components/schemas/Compat'
            description: |-
              `"lfdem"`: the reference code's numerical choices (Y^M in the rotational stresslet,
              contact relaxation time 1e-3 unless `contact_damping` says otherwise).
          - type: 'null'
        contact_damping:
          $ref: '#/components/schemas/ContactDampingSpec'
        initial:
          type:
          - string
          - 'null'
          description: |-
            Start from this LF_DEM configuration file (relative path, no `..`) instead of a
            generated packing; `n` and `size_ratio` are then taken from the file.
        kn:
          type: number
          format: double
          description: Normal and tangential contact stiffness, units F0/a.
        kt:
          type: number
          format: double
        lubrication:
          $ref: '#/components/schemas/LubricationSpec'
        max_displacement:
          type: number
          format: double
          description: Largest displacement per time step, units of the small radius.
        mu:
          type: number
          format: double
          description: Friction coefficient μ.
        n:
          type: integer
          description: Number of particles.
          minimum: 0
        output_every_strain:
          type: number
          format: double
          description: Strain between output points (before and after the rotation).
        replicas:
          type: integer
          format: int32
          description: Independent packings (seeds seed, seed+1, …); only 1 so far.
          minimum: 0
        seed:
          type: integer
          format: int64
          description: Seed of the packing.
          minimum: 0
        size_ratio:
          type: number
          format: double
          description: Radius ratio of the two species (equal volume fractions).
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
          type: string
          description: '`invalid`, `jammed`, `engine_error`, `internal`.'
    GwMethod:
      type: string
      description: Solution method of the GW fabric equation.
      enum:
      - exact
      - adaptive
    GwParams:
      type: object
      description: |-
        GW model parameters (see `../shared/docs/gw-model.md`). The defaults are the values in the
        text of the shear-rotation paper; the caption of its Fig. 3 swaps `alpha0` and `chi0`.
      properties:
        alpha0:
          type: number
          format: double
        beta:
          type: number
          format: double
        chi0:
          type: number
          format: double
        method:
          $ref: '#/components/schemas/GwMethod'
          description: How the fabric ODE is solved.
        phi_j:
          type: number
          format: double
        phi_rcp:
          type: number
          format: double
      additionalProperties: false
    Half:
      type: string
      description: Which part of the disc.
      enum:
      - full
      - upper
      - lower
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
      type: object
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
        gw:
          oneOf:
          - $ref: '#/components/schemas/GwParams'
            description: GW model parameters; only for `kind = "gw"`. Missing fields take the paper's values.
          - type: 'null'
        kind:
          $ref: '#/components/schemas/Kind'
        label:
          type:
          - string
          - 'null'
        output:
          $ref: '#/components/schemas/OutputSpec'
          description: Output strains (GW); a DEM job outputs every `dem.output_every_strain` instead.
        phi:
          type: number
          format: double
          description: Solid volume fraction.
        protocol:
          $ref: '#/components/schemas/Protocol'
        tags:
          type: array
          items:
            type: string
        tolerance:
          type: number
          format: double
          description: |-
            Accuracy asked for: relative tolerance of the adaptive integrator (GW). The exact GW
            method is accurate to rounding whatever this says.
      additionalProperties: false
    JobStatus:
      type: string
      description: |-
        Lifecycle: `queued → running → succeeded | failed | cancelled`; a running job asked to
        stop is `cancel_requested` until its worker stops it.
      enum:
      - queued
      - running
      - cancel_requested
      - succeeded
      - failed
      - cancelled
    JobView:
      allOf:
      - $ref: '#/components/schemas/JobRecord'
      - type: object
        required:
        - links
        properties:
          eta_s:
            type:
            - number
            - 'null'
            format: double
            description: Estimated seconds to completion, from progress so far (running jobs).
          links:
            $ref: '#/components/schemas/Links'
      description: A job as the API shows it.
    Kind:
      type: string
      description: Which physics answers the job.
      enum:
      - gw
      - dem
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
        points:
          type:
          - integer
          - 'null'
          format: int64
          minimum: 0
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
      additionalProperties: false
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
      properties:
        eta12_ss:
          type: number
          format: double
          description: The normalisation (units of η0).
        half:
          $ref: '#/components/schemas/Half'
        quantity:
          $ref: '#/components/schemas/Quantity'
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
            minimum: 0
        additionalProperties: false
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
        field:
          type: string
          description: Field path, e.g. `protocol.theta_deg[3]`, or the query parameter's name.
        message:
          type: string
    Protocol:
      type: object
      description: |-
        The shear-rotation protocol: preshear along e1, then rotate the flow direction by θ about
        the gradient axis e2 and keep shearing.
      required:
      - theta_deg
      - strain
      properties:
        preshear:
          $ref: '#/components/schemas/Preshear'
        rate:
          type:
          - number
          - 'null'
          format: double
          description: Shear rate in 1/s; models are rate independent, experiments need it.
        strain:
          type: number
          format: double
          description: Strain accumulated after the rotation.
        theta_deg:
          $ref: '#/components/schemas/ThetaList'
          description: Rotation angles in degrees, each applied to the same preshear state.
      additionalProperties: false
    Quantity:
      type: string
      description: Which viscosity a map shows.
      enum:
      - eta12
      - eta32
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
    Spacing:
      type: string
      enum:
      - linear
      - log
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
        maximum: 180
        minimum: -180
      - type: array
        items:
          type: number
          maximum: 180
          minimum: -180
        minItems: 1
      description: rotation angle(s) in degrees
tags:
- name: jobs
- name: streams
- name: figures
- name: service
