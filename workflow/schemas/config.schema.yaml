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
  error_budget:
    description: the error budget of simulated datasets (one error source at a time towards the paper's)
    type: object
    additionalProperties: false
    default: {}
    properties:
      full: {type: boolean, default: false, description: "render the paper-like tracking session and run full_count trials (heavy)"}
      n_frames:
        type: array
        items: {type: integer, minimum: 5}
        minItems: 1
        default: [10, 20, 30]
        description: N of the budget's trials
      count: {type: integer, minimum: 2, default: 3, description: trials per N and source (small mode)}
      full_count: {type: integer, minimum: 2, default: 50, description: trials per N and source with full}
      click_px: {type: number, minimum: 0, default: 1.5, description: "click error std per axis at the top row, px"}
      click_growth: {type: number, minimum: 0, default: 1.0, description: "relative growth of the click std to the bottom row"}
      outlier_fractions:
        type: array
        items: {type: number, minimum: 0, maximum: 1}
        default: [0.0, 0.3, 0.6]
        description: fractions of frames whose single line is a brighter wrong one
      line_noise_px:
        type: array
        items: {type: number, exclusiveMinimum: 0}
        default: [1.0]
        description: Gaussian noise (px per axis) added to every candidate's points
      all_outlier_fraction: {type: number, minimum: 0, maximum: 1, default: 0.3, description: outlier fraction of the all-sources session}
      all_line_noise_px: {type: number, minimum: 0, default: 1.0, description: line noise of the all-sources session}
      paper_tracking: {type: string, default: config/error_budget/paper_tracking.yaml, description: "simulation overrides of the paper-like tracking"}
