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
  candidate_prior:
    type: object
    additionalProperties: false
    description: physics prior on line candidates (planecal.candidate_prior); shadowed candidates are demoted from RANSAC's samples
    default: {}
    properties:
      enabled: {type: boolean, default: true, description: "apply the prior"}
      max_angle_deg: {type: number, minimum: 0, default: 8.0, description: "largest image angle between a candidate and the echo it shadows (measured on the default session: back faces < 0.3 deg, reverberations < 5.1 deg)"}
      min_overlap: {type: number, minimum: 0, maximum: 1, default: 0.5, description: "share of the deeper candidate's scan lines the shallower one must cover"}
      min_gap_mm: {type: number, minimum: 0, default: 1.5, description: "smallest gap along the scan lines (displayed mm); closer candidates are one echo"}
      max_gap_mm: {type: number, minimum: 0, default: 8.0, description: "largest gap for a plate back face (displayed mm; 8 mm PMMA shows at 4.5 mm)"}
      reverberation_order: {type: integer, minimum: 1, default: 3, description: "reverberations up to this multiple of the face-to-surface range are covered (1 = back faces only)"}
      min_strength_ratio: {type: number, minimum: 0, default: 0.3, description: "the shallower candidate's score must be at least this share of the deeper one's"}
  competing_models:
    type: object
    additionalProperties: false
    description: the check for a second consistent model after RANSAC (planecal.competing)
    default: {}
    properties:
      enabled: {type: boolean, default: true, description: "run the check"}
      min_frame_fraction: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.5, description: "a competitor counts when it explains at least this share of the frames"}
      min_offset_mm: {type: number, minimum: 0, default: 1.0, description: "RMS distance of the two models' mapped inlier end points below which they are one surface"}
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
