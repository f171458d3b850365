# Default parameters of the simulated acquisition session (planecal.simulate).
# Units: mm, degrees (in this file only, for readability), px, m/s, MHz, dB.
# Every key is documented in docs/simulation.md with where its value comes from.
# A --config file overrides any subset of these keys (same nesting); unknown keys are refused.

session:
  name: null                   # dataset name; null = the output folder's name
  n_intrinsics_images: 20      # checkerboard images for the camera intrinsics (paper-like: 15-25)
  n_single_plane: 30           # frames of sequence single_plane (the paper: 30)
  n_multi_plane: 30            # frames of sequence multi_plane (Fig. 12)
  n_validation: 10             # wire-phantom frames
  workers: 2                   # processes rendering frames; results do not depend on it

speed_of_sound:
  scanner: 1540.0              # assumed by the beamformer (soft-tissue convention)
  water: 1482.0                # water at 20 C (Marczak 1997: 1482.3)
  gel_factor: 1.03             # wire-phantom gel vs water: "about 3% faster" (paper, sec. 6.1)

camera:                        # Point Grey Grasshopper2 GS2-FW-14S5 (Sony ICX285, 6.45 um px)
  image_size: [1384, 1032]     # width, height (px)
  focal_mm: 12.0               # C-mount lens; fx = focal / pixel pitch
  pixel_um: 6.45
  principal_offset_px: [6.0, -4.5]            # principal point offset from the image centre
  distortion: [-0.115, 0.085, 0.0006, -0.0004, 0.0]   # k1 k2 p1 p2 k3 (OpenCV order)
  position_mm: [40.0, -480.0, 700.0]          # camera centre in the tank frame (z up, floor = 0)
  look_at_mm: [0.0, 10.0, 60.0]               # point on the optical axis (tank frame)
  blur_sigma_px: 0.8           # optical/defocus blur (Gaussian sigma) applied to every image
  full_well_e: 18000.0         # ICX285 full-well capacity (shot noise)
  read_noise_e: 10.0           # read noise (electrons)
  gain_jitter: 0.06            # frame-to-frame exposure/illumination variation (relative)
  vignetting: 0.35             # relative fall-off at the image corners (cos^4-like)
  light_gradient: 0.25         # linear illumination gradient across the image (relative)

boards:                        # inner corners rows x columns (one even, one odd), square size
  intrinsics: {rows: 7, columns: 10, square_mm: 20.0}
  probe: {rows: 5, columns: 6, square_mm: 10.0}
  floor: {rows: 7, columns: 8, square_mm: 12.0}
  wedge: {rows: 5, columns: 8, square_mm: 12.0}
  wires: {rows: 5, columns: 6, square_mm: 10.0}
  margin_squares: 0.6          # white border around the squares (in squares)

probe:                         # curvilinear 2-5 MHz abdominal probe (e.g. SonoSite C60: 60 mm radius)
  radius_mm: 60.0              # array radius = distance virtual apex -> probe face
  fan_angle_deg: 60.0          # total field of view
  depth_mm: 130.0              # imaging depth from the face (paper: 130 mm)
  center_mhz: 3.0              # 2-4 MHz (paper's transducer)
  # marker_from_probe is built from: the board origin in the probe frame (apex origin, x lateral,
  # y axial down, z elevation) and small mounting angles; see scene.py.
  marker_offset_mm: [-30.0, -95.0, -42.0]
  marker_tilt_deg: 40.0        # board tilt towards the camera about the probe's x axis
  marker_mount_error_deg: [2.5, -1.5, 3.0]    # extra rotation (xyz, deg) of the bracket

scanner:                       # the scanner's display and the frame grabber
  image_size: [640, 480]       # width, height (px), as the paper's Titan
  display_spacing_mm: 0.30     # scan converter's isotropic pixel at the scanner's speed of sound
  fit_depth: false             # true: the display zooms to the depth as a scanner does when its depth is
                               # changed: the fan's height fills the image rows less twice top_margin_px
                               # (display_spacing_mm is then not used; 130 mm depth gives 0.3001 mm)
  grabber_aspect: 1.012        # frame grabber horizontal resampling (image px is this much wider)
  top_margin_px: 10            # rows above the probe-face corners
  n_beams: 256                 # scan lines across the fan
  sample_mm: 0.1               # RF envelope sampling along each line (display range)
  dynamic_range_db: 55.0       # log compression
  gain_db: 0.0                 # overall gain offset
  line_sweep_s: 0.085          # first to last scan line of a frame (fired in sequence); acts on moving
                               # acquisitions only (streams.*); PLUS water-tank recording: 85 ms; 0 = all at once
  first_line: right            # left | right: the image side fired first (PLUS water-tank recording: right)
  stamp_at: middle             # start | middle | end: the instant of the sweep a video time stamp marks

beam:                          # point-spread function (FWHM) and elevation beam thickness
  axial_fwhm_near_mm: 0.55     # ~1.5 wavelengths at 3 MHz near the face
  axial_fwhm_far_mm: 0.95      # lower centre frequency at depth (attenuation downshift)
  lateral_fwhm_rad: 0.020      # angular lateral resolution: FWHM = range-from-apex x this
  elevation_fwhm_focus_mm: 2.6 # elevation (slice) thickness at the lens focus
  elevation_focus_mm: 65.0     # elevation lens focal depth from the face
  elevation_divergence: 0.14   # FWHM growth per mm away from the focus
  elevation_samples: 11        # elevation offsets integrated per scan line

media:
  water_attenuation_db_cm_mhz: 0.0022   # water at 20 C (f^2 law, ~linear over 2-4 MHz)
  gel_attenuation_db_cm_mhz: 0.5        # 403 GS LE: 0.5 dB/cm/MHz
  water_scatter: 0.012        # backscatter amplitude of water (particles), relative to gel = 1
  gel_scatter: 1.0
  plate_scatter: 0.03         # inside the plate, below its surface (weak, attenuated)
  plate_attenuation_db_cm_mhz: 3.0
  electronic_noise: 0.006     # receiver noise amplitude (before TGC), relative to gel speckle
  tgc_water_db_cm: 1.2        # operator's TGC slope in the water tank (round trip)
  tgc_gel_db_cm: 3.0          # TGC in the gel (matched to its attenuation)
  bubbles_per_frame: 3.0      # mean number of small free bubbles in the water near the beam

surfaces:                      # specular + diffuse reflection; amplitudes relative to gel speckle (RMS 1)
  plate_specular: 30.0         # top face of the floor plate (acrylic, R ~ 0.35) at normal incidence
  plate_lobe_deg: 9.0          # specular lobe width (roughness); weak echo far off normal
  plate_diffuse: 2.5           # diffuse (rough-surface) part, keeps oblique echoes visible
  glass_specular: 2.2          # glass tank floor, relative to the plate (R ~ 0.8 vs 0.35)
  plate_thickness_mm: 8.0      # second (bottom) face of the plate
  plate_speed: 2730.0          # acrylic
  second_surface: 0.35         # bottom face amplitude (relative, before transmission losses)
  wall_specular: 60.0          # glass tank wall
  wall_lobe_deg: 5.0
  wall_diffuse: 1.2
  probe_face_reflectance: 0.3  # lens reflectivity for reverberations probe <-> plane
  wire: 150.0                  # nylon wire (0.1 mm) point scatterer amplitude (bright, like real wires)

tank:                          # glass tank; tank frame: origin on the floor centre, z up
  size_mm: [520.0, 360.0]      # inner length (x), width (y)
  water_level_mm: 150.0

phantoms:
  floor_plate_mm: [340.0, 250.0]    # floor phantom plate (acrylic, lies on the glass tank floor)
  floor_marker_at_mm: [-145.0, 100.0] # board origin on the plate (tank x, y), near a corner
  wedge_center_mm: [10.0, 0.0]      # multi-plane phantom centre on the tank floor
  wedge_top_mm: [50.0, 40.0]        # flat top (x, y) of the frustum
  wedge_height_mm: 28.0             # height of its flat top above its base plate
  wedge_slopes_deg: [24.0, 32.0, 18.0, 28.0]   # +x, -x, +y, -y facets (distinct angles)
  wedge_plinth_mm: [300.0, 240.0, 6.0]         # base plate (the base plane): x, y, thickness
  wires_center_mm: [0.0, 0.0]       # wire phantom box (on the floor of the empty tank)
  wires_box_mm: [200.0, 150.0, 160.0]  # 403 GS LE-like: length, width, height

motion:
  mode: freehand               # freehand | translation | parallel_axis | point_rotation
  height_mm: [35.0, 105.0]     # probe-face-to-plane distance along the central beam
  heading_deg: 35.0            # +- rotation about the vertical (the plane normal)
  inplane_tilt_deg: 22.0       # +- rotation about the probe's elevation axis (line tilt)
  elevation_tilt_deg: 18.0     # +- rotation about the probe's lateral axis (obliquity)
  region_mm: [90.0, 50.0]      # +- extent of the imaged points over the plate
  degenerate_axis_deg: 0.0     # parallel_axis: direction of the axis in the floor plane
  max_board_obliquity_deg: 62.0   # reject poses whose probe board the camera sees too obliquely

distractors:                   # frames where a spurious structure outshines the plane
  fraction: 0.30               # frames given an event (9 of 30); events and the frames whose own
                               # reverberation wins give 8-10 wrong of 30 (the paper: 9 of 30)
  kinds: [bubble_ringdown, plate_edge]   # cycled over the chosen frames (also: reverberation)
  ringdown_amplitude: 5.0      # bubble on the probe face: ring-down streak (per 0.1 mm sample)
  ringdown_decay_mm: 250.0     # e-folding length of the ring-down along its scan line
  ringdown_bubble_mm: 0.6      # diameter of the bubble stuck on the probe face
  reverberation_height_mm: [26.0, 34.0]   # probe held close and square to the plane
  plate_edge_share: [0.26, 0.38]   # plate_edge: share of the fan's width still on the plate

streams:                       # a moving acquisition: PLUS video + tracker buffers (planecal.simulate.streams)
  motion: bounce               # bounce (up and down over the floor: temporal calibration) | freehand (rocking sweep)
  duration_s: 12.0             # the video's length
  video_hz: 11.5               # PLUS water-tank recording: 201 frames over 17.4 s
  tracker_hz: 46.0             # PLUS water-tank recording: 801 samples over 17.4 s
  tracker_lag_s: -0.065        # tracker stamp minus video stamp of one event (PLUS convention; PLUS: -0.065 s)
  stamp_jitter_s: 0.002        # video time stamp noise (std)
  margin_s: 1.5                # tracker samples before and after the video
  height_mm: 60.0              # probe face to the plate along the central beam, mean
  amplitude_mm: 13.0           # bounce: half the up-and-down swing (26 mm peak to peak in the PLUS recording)
  frequency_hz: 1.0            # bounce: main up-and-down frequency (about 1 Hz in the PLUS recording)
  inplane_tilt_deg: -8.0       # bounce: mean tilt of the floor line in the image (-7.9 deg in the PLUS recording)
  rock_deg: 1.5                # bounce: rocking about the probe's axes (the PLUS tracker: 0.7-1.8 deg RMS)
  freehand_tilt_deg: 20.0      # freehand: +- rotation in the scan plane (line tilt)
  freehand_obliquity_deg: 15.0 # freehand: +- rotation about the lateral axis
  freehand_heading_deg: 25.0   # freehand: +- rotation about the vertical
  freehand_period_s: 6.0       # freehand: period of the slowest rocking component

validation:
  tilt_deg: 8.0                # +- probe tilt on the gel surface
  offset_mm: [5.0, 30.0]       # +- lateral / along-wire position of the contact point
