openapi: 3.1.0
info:
  title: Virtual Friend
  summary: 'A virtual partner who reacts to the person in your video: REST uploads, WebSocket pose streams.'
  description: |-
    Upload a video of one person; get back a virtual partner who reacts to them — the composited
    video, and the tracked person's and the friend's 3D poses as a stream while the job runs.

    **Errors** are always `{"error": {"code", "message", "field"?}}`.

    **Auth**: with `VFRIEND_API_KEY` set, every route needs `Authorization: Bearer <key>`
    (WebSockets may pass `?token=<key>` instead: browsers cannot set headers on them) — except
    `/healthz`, the viewer page (`/`, `/static/...`) and these docs.

    **WebSockets** (not describable in OpenAPI; both send binary msgpack messages):

    - `WS /v1/jobs/{job_id}/stream[?from=N]` — one message per frame, in order, from frame
      position `N` (default 0): `{"type": "frame", "frame", "timestamp", "a_pose", "b_pose",
      "state", "confidence", "published_at"?, "sent_at"}` (poses: 14 × [x, y, z] metres, world,
      y up, or null; `published_at`: the server's Unix time when the pipeline produced the frame,
      on frames streamed live; `sent_at`: when the server sent the message), then one
      `{"type": "summary", "state", ...}` and a normal close. A late or reconnecting client gets
      every frame from `N` on, none lost or repeated; many clients may watch one job. Refused
      with HTTP 401 / 404 / 422 before the upgrade (error body as above).
    - `WS /v1/live?model=ID[&lag=0&layers=L&particles=P&warmup=15]` — send
      `{"jpeg": <bytes>, "t": <any>}` per webcam frame; each processed frame is answered with
      `{"type": "live", "seq", "frame", "a_pose", "b_pose", "state", "confidence", "learning",
      "dropped", "t"}`; frames it cannot keep up with are dropped (the oldest waiting first) and
      counted in `dropped`; a message it cannot use is answered `{"type": "error", "seq",
      "message"}` and the connection stays open.
  version: 0.1.0
paths:
  /healthz:
    get:
      tags:
      - health
      summary: Healthz
      description: 'Liveness: the process answers. Never needs the API key.'
      operationId: healthz_healthz_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Health'
      security: []
  /readyz:
    get:
      tags:
      - health
      summary: Readyz
      description: 'Readiness: 200 once every built-in model is trained and jobs can run, 503 before (and
        while Redis cannot be reached).'
      operationId: readyz_readyz_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Readiness'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '503':
          description: built-in models are still being built (or failed), or Redis cannot be reached
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Readiness'
      security:
      - apiKey: []
  /metrics:
    get:
      tags:
      - health
      summary: Metrics
      description: |-
        Prometheus text: jobs by state, frames processed, stage frames per second, live mode; with
        Redis also the queue (length, pending entries, consumer lag), active workers and whether Redis answers.
      operationId: metrics_metrics_get
      responses:
        '200':
          description: Successful Response
          content:
            text/plain:
              schema:
                type: string
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
  /v1/models:
    get:
      tags:
      - models
      summary: List Models
      description: 'Every model: the built-in ones first, then by creation time.'
      operationId: list_models_v1_models_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelList'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
    post:
      tags:
      - models
      summary: Create Model
      description: |-
        Train a model in the background — from the synthesiser (JSON body) or from uploaded motion
        files (multipart) — answered 202 at once; poll ``status_url`` until ``ready`` or ``failed``.
      operationId: create_model_v1_models_post
      requestBody:
        content:
          application/json:
            schema:
              properties:
                synth:
                  type: string
                  enum:
                  - handshake
                  - push
                  - pull
                  title: Synth
                  description: the action to synthesise
                takes:
                  type: integer
                  maximum: 16.0
                  minimum: 1.0
                  title: Takes
                  description: synthesised takes to train on
                  default: 4
                seed:
                  type: integer
                  maximum: 2147483647.0
                  minimum: 0.0
                  title: Seed
                  description: seed of the synthesiser and of the HMMs' initialisation
                  default: 0
                n_states:
                  anyOf:
                  - type: integer
                    maximum: 60.0
                    minimum: 2.0
                  - type: 'null'
                  title: N States
                  description: 'HMM states; default (null): chosen by BIC among 20, 25, ..., 40'
              additionalProperties: false
              type: object
              required:
              - synth
              title: SynthModelRequest
              description: Train a model from the built-in procedural interaction synthesiser.
          multipart/form-data:
            schema:
              properties:
                file:
                  items:
                    type: string
                    format: binary
                  type: array
                  maxItems: 2
                  minItems: 1
                  description: one native .npz interaction file (vfriend data synth), or a BVH pair (A's
                    then B's)
                action:
                  type: string
                  description: the action to train, where the data holds several
                name:
                  type: string
                  maxLength: 200
                seed:
                  type: integer
                  minimum: 0.0
                n_states:
                  type: integer
                  maximum: 60.0
                  minimum: 2.0
                  description: 'HMM states (default: chosen by BIC among 20, 25, ..., 40)'
              type: object
              required:
              - file
        required: true
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelInfo'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '413':
          description: upload over the size limit
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '415':
          description: neither JSON nor a multipart upload of .npz / .bvh files
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
  /v1/models/{model_id}:
    get:
      tags:
      - models
      summary: Get Model
      operationId: get_model_v1_models__model_id__get
      parameters:
      - name: model_id
        in: path
        required: true
        schema:
          type: string
          title: Model Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelInfo'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
    delete:
      tags:
      - models
      summary: Delete Model
      description: Remove a model and its file (built-in models cannot be removed).
      operationId: delete_model_v1_models__model_id__delete
      parameters:
      - name: model_id
        in: path
        required: true
        schema:
          type: string
          title: Model Id
      responses:
        '204':
          description: Successful Response
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '409':
          description: a built-in model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
  /v1/jobs:
    post:
      tags:
      - jobs
      summary: Create Job
      description: |-
        Upload a video and start a job: 201 with where to watch it. The video is checked by
        decoding it first; limits on size, duration and frame size apply.
      operationId: create_job_v1_jobs_post
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              $ref: '#/components/schemas/Body_create_job_v1_jobs_post'
      responses:
        '201':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobCreated'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed field, a video that does not decode or is over the duration / frame
            size limits, or a model not of the 14-vertex body
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '409':
          description: the model is not ready
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '413':
          description: upload over the size limit
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '415':
          description: not a video (empty, or no known container)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '503':
          description: too many jobs are waiting
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
    get:
      tags:
      - jobs
      summary: List Jobs
      description: Jobs, newest first, ``limit`` at a time from ``offset``; optionally only those in ``state``.
      operationId: list_jobs_v1_jobs_get
      parameters:
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 200
          minimum: 1
          default: 50
          title: Limit
      - name: offset
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000000000
          minimum: 0
          default: 0
          title: Offset
      - name: state
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^(queued|running|done|failed|cancelled|interrupted)$
          - type: 'null'
          title: State
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobList'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
  /v1/jobs/{job_id}:
    get:
      tags:
      - jobs
      summary: Get Job
      description: State, progress, per-stage figures (live while it runs), the summary once done, the
        error if it failed.
      operationId: get_job_v1_jobs__job_id__get
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobInfo'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
    delete:
      tags:
      - jobs
      summary: Delete Job
      description: |-
        A queued or running job is cancelled: it stops, its files are removed, and it stays
        listed as ``cancelled``. A finished job is removed with its files.
      operationId: delete_job_v1_jobs__job_id__delete
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      responses:
        '204':
          description: Successful Response
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
  /v1/jobs/{job_id}/video:
    get:
      tags:
      - jobs
      summary: Get Video
      description: The composited video once the job is done; HTTP Range requests are answered 206.
      operationId: get_video_v1_jobs__job_id__video_get
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      - name: format
        in: query
        required: false
        schema:
          type: string
          pattern: ^(webm|mp4)$
          description: webm (VP8) or mp4 (MPEG-4 Part 2)
          default: webm
          title: Format
        description: webm (VP8) or mp4 (MPEG-4 Part 2)
      responses:
        '200':
          description: the composited video
          content:
            video/webm: {}
            video/mp4: {}
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '206':
          content:
            video/webm: {}
            video/mp4: {}
          description: part of it (HTTP Range)
        '409':
          description: the job is not done
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '416':
          description: the requested range is not satisfiable
      security:
      - apiKey: []
  /v1/jobs/{job_id}/poses:
    get:
      tags:
      - jobs
      summary: Get Poses
      description: |-
        The pose stream file: msgpack records back to back (the last one the summary), or JSON with
        ``Accept: application/json`` (or ``format=json``), or one person as BVH (``format=bvh``,
        ``person=friend|tracked``). While a job runs it holds the frames done so far.
      operationId: get_poses_v1_jobs__job_id__poses_get
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          title: Job Id
      - name: format
        in: query
        required: false
        schema:
          anyOf:
          - type: string
            pattern: ^(msgpack|json|bvh)$
          - type: 'null'
          description: 'msgpack (default), json, or bvh: one person''s motion as BVH (CMU joint names,
            centimetres), the frames that have that person''s pose'
          title: Format
        description: 'msgpack (default), json, or bvh: one person''s motion as BVH (CMU joint names, centimetres),
          the frames that have that person''s pose'
      - name: person
        in: query
        required: false
        schema:
          type: string
          pattern: ^(friend|tracked)$
          description: 'with format=bvh: the generated friend or the tracked person'
          default: friend
          title: Person
        description: 'with format=bvh: the generated friend or the tracked person'
      responses:
        '200':
          description: 'the pose records (msgpack stream), JSON {frames, summary} with Accept: application/json
            or format=json, or one person as BVH text with format=bvh'
          content:
            application/json:
              schema:
                type: object
                properties:
                  frames:
                    type: array
                    items:
                      type: object
                  summary:
                    type:
                    - object
                    - 'null'
            application/x-msgpack: {}
            text/plain: {}
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '409':
          description: the job has no poses yet
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
  /v1/samples:
    get:
      tags:
      - samples
      summary: List Samples
      description: Sample videos the server offers (the data dir's ``samples/`` and ``vfriend serve --samples
        DIR``).
      operationId: list_samples_v1_samples_get
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SampleList'
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
  /v1/samples/{name}:
    get:
      tags:
      - samples
      summary: Get Sample
      operationId: get_sample_v1_samples__name__get
      parameters:
      - name: name
        in: path
        required: true
        schema:
          type: string
          title: Name
      responses:
        '200':
          description: the sample video
          content:
            video/mp4: {}
        '401':
          description: missing or wrong API key
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '422':
          description: a malformed parameter (the field is named)
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
        '404':
          description: no such job or model
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ErrorResponse'
      security:
      - apiKey: []
components:
  schemas:
    Body_create_job_v1_jobs_post:
      properties:
        video:
          type: string
          format: binary
          contentMediaType: application/octet-stream
          title: Video
          description: the video of one person, static camera (mp4, mov, webm, mkv, avi)
        model:
          type: string
          maxLength: 100
          minLength: 1
          title: Model
          description: model id, e.g. synth-handshake
        lag:
          type: integer
          maximum: 120.0
          minimum: 0.0
          title: Lag
          description: trellis lag in frames
          default: 10
        layers:
          type: integer
          maximum: 30.0
          minimum: 1.0
          title: Layers
          description: annealing layers of the tracker
          default: 10
        particles:
          type: integer
          maximum: 4096.0
          minimum: 16.0
          title: Particles
          description: particles per layer
          default: 256
        estimate_size:
          type: boolean
          title: Estimate Size
          description: 'the tracker estimates the person''s size against the model''s from the silhouettes
            (default: the model''s size)'
          default: false
      type: object
      required:
      - video
      - model
      title: Body_create_job_v1_jobs_post
    ErrorDetail:
      properties:
        code:
          type: string
          title: Code
          description: machine-readable error code, e.g. 'not_found', 'invalid_video', 'too_large'
        message:
          type: string
          title: Message
          description: what went wrong and what was expected
        field:
          anyOf:
          - type: string
          - type: 'null'
          title: Field
          description: the request field at fault, where there is one
      type: object
      required:
      - code
      - message
      title: ErrorDetail
    ErrorResponse:
      properties:
        error:
          $ref: '#/components/schemas/ErrorDetail'
      type: object
      required:
      - error
      title: ErrorResponse
      description: 'Every error the API answers: ``{"error": {"code", "message", "field"?}}``.'
    Health:
      properties:
        status:
          type: string
          const: ok
          title: Status
      type: object
      required:
      - status
      title: Health
    JobCreated:
      properties:
        id:
          type: string
          title: Id
        status_url:
          type: string
          title: Status Url
        stream_url:
          type: string
          title: Stream Url
          description: 'WebSocket path: one msgpack message per frame, then a summary'
        video_url:
          type: string
          title: Video Url
      type: object
      required:
      - id
      - status_url
      - stream_url
      - video_url
      title: JobCreated
    JobInfo:
      properties:
        id:
          type: string
          title: Id
        state:
          type: string
          enum:
          - queued
          - running
          - done
          - failed
          - cancelled
          - interrupted
          title: State
        model:
          type: string
          title: Model
        created_at:
          type: number
          title: Created At
          description: Unix time, seconds
        started_at:
          anyOf:
          - type: number
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: number
          - type: 'null'
          title: Finished At
        progress:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Progress
          description: fraction of the video's frames processed, 0..1
        frames_done:
          type: integer
          title: Frames Done
        frames_total:
          anyOf:
          - type: integer
          - type: 'null'
          title: Frames Total
          description: frames of the uploaded video (as decoded)
        options:
          $ref: '#/components/schemas/JobOptions'
        stages:
          additionalProperties:
            $ref: '#/components/schemas/StageFigures'
          type: object
          title: Stages
          description: per-stage figures, live while the job runs
        summary:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Summary
          description: the run's summary once done (frames, fps, stages, ...)
        error:
          anyOf:
          - type: string
          - type: 'null'
          title: Error
        input_name:
          anyOf:
          - type: string
          - type: 'null'
          title: Input Name
          description: the client's file name (shown only, never used as a path)
        worker:
          anyOf:
          - type: string
          - type: 'null'
          title: Worker
          description: 'the worker that runs or ran it (''local'': the server''s own pool)'
        attempts:
          type: integer
          minimum: 0.0
          title: Attempts
          description: 'how many times a worker started it (more than 1: a worker died mid-job)'
          default: 0
        status_url:
          type: string
          title: Status Url
        stream_url:
          type: string
          title: Stream Url
        video_url:
          type: string
          title: Video Url
        poses_url:
          type: string
          title: Poses Url
      type: object
      required:
      - id
      - state
      - model
      - created_at
      - progress
      - frames_done
      - options
      - stages
      - status_url
      - stream_url
      - video_url
      - poses_url
      title: JobInfo
    JobList:
      properties:
        jobs:
          items:
            $ref: '#/components/schemas/JobInfo'
          type: array
          title: Jobs
        total:
          type: integer
          title: Total
        limit:
          type: integer
          title: Limit
        offset:
          type: integer
          title: Offset
      type: object
      required:
      - jobs
      - total
      - limit
      - offset
      title: JobList
    JobOptions:
      properties:
        lag:
          type: integer
          title: Lag
          description: trellis lag in frames
        layers:
          type: integer
          title: Layers
          description: annealing layers of the tracker
        particles:
          type: integer
          title: Particles
          description: particles per layer
        estimate_size:
          type: boolean
          title: Estimate Size
          description: 'the tracker estimates the person''s size (jobs made before this option: false)'
          default: false
      type: object
      required:
      - lag
      - layers
      - particles
      title: JobOptions
    ModelInfo:
      properties:
        id:
          type: string
          title: Id
        name:
          type: string
          title: Name
        action:
          anyOf:
          - type: string
          - type: 'null'
          title: Action
        state:
          type: string
          enum:
          - training
          - ready
          - failed
          title: State
        builtin:
          type: boolean
          title: Builtin
        source:
          type: string
          title: Source
          description: '''synth:ACTION'' or ''upload'''
        created_at:
          type: number
          title: Created At
          description: Unix time, seconds
        meta:
          additionalProperties: true
          type: object
          title: Meta
          description: 'training figures once ready: takes, frames, n_states, joints, fps, train_seconds'
        error:
          anyOf:
          - type: string
          - type: 'null'
          title: Error
          description: why training failed
        status_url:
          type: string
          title: Status Url
      type: object
      required:
      - id
      - name
      - action
      - state
      - builtin
      - source
      - created_at
      - meta
      - status_url
      title: ModelInfo
    ModelList:
      properties:
        models:
          items:
            $ref: '#/components/schemas/ModelInfo'
          type: array
          title: Models
      type: object
      required:
      - models
      title: ModelList
    Readiness:
      properties:
        ready:
          type: boolean
          title: Ready
          description: true once every built-in model is ready
        models:
          additionalProperties:
            type: string
          type: object
          title: Models
          description: state of each built-in model, by action
        queued_jobs:
          type: integer
          title: Queued Jobs
        running_jobs:
          type: integer
          title: Running Jobs
        backend:
          type: string
          enum:
          - sqlite
          - redis
          title: Backend
          description: where jobs and their state live
          default: sqlite
        problem:
          anyOf:
          - type: string
          - type: 'null'
          title: Problem
          description: why the server is not ready, where it is not
      type: object
      required:
      - ready
      - models
      - queued_jobs
      - running_jobs
      title: Readiness
    Sample:
      properties:
        name:
          type: string
          title: Name
        url:
          type: string
          title: Url
      type: object
      required:
      - name
      - url
      title: Sample
    SampleList:
      properties:
        samples:
          items:
            $ref: '#/components/schemas/Sample'
          type: array
          title: Samples
      type: object
      required:
      - samples
      title: SampleList
    StageFigures:
      properties:
        frames:
          type: integer
          title: Frames
          default: 0
        fps:
          type: number
          title: Fps
          default: 0.0
        busy_fps:
          anyOf:
          - type: number
          - type: 'null'
          title: Busy Fps
        queue_depth:
          anyOf:
          - type: integer
          - type: 'null'
          title: Queue Depth
        max_queue_depth:
          anyOf:
          - type: integer
          - type: 'null'
          title: Max Queue Depth
        latency_ms_p50:
          anyOf:
          - type: number
          - type: 'null'
          title: Latency Ms P50
        latency_ms_p95:
          anyOf:
          - type: number
          - type: 'null'
          title: Latency Ms P95
      additionalProperties: true
      type: object
      title: StageFigures
      description: 'One pipeline stage''s figures (latencies in milliseconds: the time a frame waited
        plus was processed).'
  securitySchemes:
    apiKey:
      type: http
      scheme: bearer
      description: the server's VFRIEND_API_KEY (only when it is set; WebSockets may send ?token=<key>)
