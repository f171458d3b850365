$schema: "https://json-schema.org/draft/2020-12/schema"
description: planecal pipeline configuration (config/config.yaml)
type: object
additionalProperties: false
required: [datasets, simulate, tracking, ransac, refine, trials, evaluation, report, rerun]
properties:
  datasets:
    description: '"auto" (every data/*/dataset.yaml plus the simulated sessions) or a list of dataset folder names'
    oneOf:
      - const: auto
      - type: array
        items: {type: string, pattern: "^[A-Za-z0-9_.-]+$"}
        minItems: 1
  exclude:
    type: array
    items: {type: string}
    default: []
  simulate:
    type: array
    items:
      type: object
      additionalProperties: false
      required: [name, seed]
      properties:
        name: {type: string, pattern: "^[A-Za-z0-9_.-]+$"}
        seed: {type: integer, minimum: 0}
        config: {type: ["string", "null"]}
  tracking:
    type: object
    additionalProperties: false
    properties:
      max_rms_px: {type: number, exclusiveMinimum: 0}
  segmentation:
    type: object
    default: {}
  ransac:
    type: object
    additionalProperties: false
    required: [threshold_px]
    properties:
      threshold_px: {type: number, exclusiveMinimum: 0}
      confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      min_iterations: {type: integer, minimum: 1}
      max_iterations: {type: integer, minimum: 1}
      seed: {type: integer, minimum: 0}
  refine:
    type: object
    additionalProperties: false
    properties:
      points: {enum: [echo, endpoints]}
  trials:
    type: object
    additionalProperties: false
    required: [n_frames, count, seed]
    properties:
      n_frames:
        type: array
        items: {type: integer, minimum: 4}
        minItems: 1
        uniqueItems: true
      count: {type: integer, minimum: 1}
      seed: {type: integer, minimum: 0}
  evaluation:
    type: object
    additionalProperties: false
    properties:
      depth_bands_mm:
        type: array
        minItems: 1
        items:
          type: array
          minItems: 2
          maxItems: 2
          items: {type: number, minimum: 0}
      speed_of_sound_correction: {enum: [scanline, scale, none]}
      speed_of_sound_axes: {enum: [both, axial]}
  report:
    type: object
    additionalProperties: false
    properties:
      table_rows:
        type: array
        items: {type: integer, minimum: 4}
  rerun:
    type: object
    additionalProperties: false
    properties:
      max_frames: {type: integer, minimum: 0}
  temporal:
    description: pairs of PLUS streams (video, tracker) whose tracker lag the `temporal` rule estimates into reports/<name>/lag.json
    type: array
    default: []
    items:
      type: object
      additionalProperties: false
      required: [name, video, tracker]
      properties:
        name: {type: string, pattern: "^[A-Za-z0-9_.-]+$", description: "report folder name"}
        video: {type: string, description: "PLUS file with the images"}
        tracker: {type: string, description: "PLUS file with the poses (may be the video file)"}
        transform: {type: ["string", "null"], default: null, description: "the probe's pose; null: ProbeToReference"}
        max_lag_s: {type: number, exclusiveMinimum: 0, default: 0.5, description: "lags searched, +-s"}
