//! Compile-time capacities and run-time parameters, in one place.
//!
//! Capacities (`const`s) size every buffer in the firmware; parameters ([`ObuConfig`]) are the
//! numbers a reader may want to change, each with its unit and source. The defaults reproduce the
//! paper as `DESIGN.md` reads it.

/// Angular slices of the circular projection (paper Fig. 2: 5 × 3 grid).
pub const SLICES: usize = 5;
/// Range rings of the circular projection.
pub const RINGS: usize = 3;
/// Cells of the circular projection, ring-major: `cell = ring * SLICES + slice`.
pub const CELLS: usize = SLICES * RINGS;
/// Cell categories of Table I.
pub const CATEGORIES: usize = 13;
/// Input planes of the Q-network: 13 one-hot category planes and one network-load plane.
pub const PLANES: usize = CATEGORIES + 1;
/// The state window W in ticks (1 s at 10 Hz; `DESIGN.md` §1).
pub const WINDOW: usize = 10;
/// Length of the network input tensor, planes × time × cells.
pub const INPUT_LEN: usize = PLANES * WINDOW * CELLS;

/// Most objects one CPM carries (and most local detections handed in per tick).
pub const MAX_OBJECTS: usize = 64;

/// Most objects the tracker (the local environment model, `tracker`) follows at once.
pub const MAX_TRACKS: usize = 64;

/// Ticks between two CPMs carrying the sensor-information container (once a second at 10 Hz:
/// ticks 0, 10, 20, …).
pub const SENSOR_INFO_PERIOD_TICKS: u32 = 10;
/// The decision tick, milliseconds: the paper's 100 ms (CPMs and BSMs at 10 Hz). The one
/// statement of the tick for the whole workspace; the host derives its seconds from it.
pub const TICK_MS: u32 = 100;

/// Largest postcard payload of one wire frame, bytes (a sensor frame or CPM with
/// [`MAX_OBJECTS`] objects needs at most about 2 KB; see `firmware/src/wire/FORMAT.md`).
pub const MAX_PAYLOAD: usize = 2304;
/// Bytes of frame header (magic, version, u16 length) before the payload.
pub const FRAME_HEADER: usize = 4;
/// Bytes of the CRC-32 after the payload.
pub const FRAME_TRAILER: usize = 4;
/// Largest wire frame, bytes: header + payload + CRC-32.
pub const MAX_FRAME: usize = FRAME_HEADER + MAX_PAYLOAD + FRAME_TRAILER;
/// Most BSMs one tick's inputs hold when assembled from the wire.
pub const MAX_RECEIVED_BSMS: usize = 256;
/// Most CPMs one tick's inputs hold when assembled from the wire.
pub const MAX_RECEIVED_CPMS: usize = 64;

/// Run-time parameters of the OBU, with the paper's defaults.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObuConfig {
    /// Radial width of one range ring, metres (3 rings × 25 m = the 75 m evaluation radius).
    pub ring_width_m: f32,
    /// Half-angle of the field of view either side of the heading, radians (three roof cameras
    /// cover the half-plane ahead: π/2).
    pub fov_half_angle_rad: f32,
    /// Share of a cell's angular width that must lie in shadow for the cell to be Occluded.
    pub occlusion_min_share: f32,
    /// Channel capacity γ, bits per second (paper: 6 Mbit/s).
    pub gamma_bps: f32,
    /// Tick length τ, seconds (paper: 100 ms).
    pub tau_s: f32,
    /// Busy-ratio thresholds between ψ levels 1|2, 2|3, 3|4, 4|5 (ETSI TS 102 687 DCC reactive
    /// thresholds for packets ≤ 500 µs).
    pub psi_thresholds: [f32; 4],
    /// BSM size on air, bytes (SAE J2735 with security overhead, about 300 B).
    pub bsm_bytes: u32,
    /// CPM header and station data, bytes (Thandavarayan et al., IEEE Access 2020).
    pub cpm_header_bytes: u32,
    /// Bytes per perceived object in a CPM.
    pub cpm_object_bytes: u32,
    /// Bytes per sensor description in the sensor-information container, sent once a second.
    pub cpm_sensor_info_bytes: u32,
    /// Sensor descriptions in that container (the three roof cameras).
    pub cpm_sensor_descriptions: u32,
    /// A received CPM's object within this distance of the ego's own position is the ego itself
    /// (connected cars see each other) and marks no Object-from-CPM, metres (2.5: half the
    /// connected vehicles' 4.54 m length, past the reporter's position noise). `docs/departures.md`.
    pub self_report_radius_m: f32,
}

impl ObuConfig {
    /// The paper's values as `DESIGN.md` reads them.
    pub const PAPER: ObuConfig = ObuConfig {
        ring_width_m: 25.0,
        fov_half_angle_rad: core::f32::consts::FRAC_PI_2,
        occlusion_min_share: 0.5,
        gamma_bps: 6.0e6,
        tau_s: 0.1,
        psi_thresholds: [0.30, 0.40, 0.50, 0.65],
        bsm_bytes: 300,
        cpm_header_bytes: 121,
        cpm_object_bytes: 35,
        cpm_sensor_info_bytes: 35,
        cpm_sensor_descriptions: 3,
        self_report_radius_m: 2.5,
    };
}

impl Default for ObuConfig {
    fn default() -> Self {
        Self::PAPER
    }
}
