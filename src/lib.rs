//! orchard-nav: navigation for a tracked orchard robot (Li et al., Appl. Sci. 2024, 14, 3231).
//!
//! The crate is a pure core inside a thin shell. Everything that decides is synchronous and takes
//! time as an input; I/O lives in small adapters at the edge.
//!
//! ```text
//!  serial bytes ─► gnss::source ─► GnssDecoder ──── GnssFix ──────┐
//!  UDP / pcap   ─► lidar::pipeline (ScanPipeline) ─ Scan ─► odometry (Odometer, its worker thread) ─ OdomPose ─┤
//!  ($GTIMU/$GPCHC on the same line) ─────────────── ImuSample ─────┤                                              │
//!  motor telemetry ─────────────────────────────── track speeds ──┤                                              │
//!                                                                 ▼                                              ▼
//!              nav::core::NavCore ⊃ nav::Navigator = fusion::Localizer (one pose, its health) ◄───────────────────┘
//!                                                 │ NavPose             │ reset the odometer (row ends)
//!                                                 ▼                     └──────────────► odometry
//!                        control::tracker (PID, 4 Hz) ─ TrackSpeeds ─► motor::machine / driver ─► CAN (SLCAN, SocketCAN, twin)
//! ```
//!
//! - [`time`]: stamps, the one time base of a run, the clocks (system, manual).
//! - [`text`]: bounded line reading and short, escaped excerpts of bad input for error messages.
//! - [`geo`]: Gauss–Krüger 6° projection, meridian convergence, the unified odometer frame (eq. 1–12).
//! - [`validate`]: reading and checking configuration files, errors that point into the file.
//! - [`msg`]: the messages that cross modules and threads.
//! - [`vehicle`]: `[vehicle]`, the chassis and where its sensors sit.
//! - [`record`]: recordings (raw bytes with receive stamps, `imu.csv`, the manifest with the time base).
//! - [`gnss`], [`lidar`], [`motor`]: the devices — a pure codec per protocol, the pipeline that
//!   any byte source feeds, a thin adapter, and the twin's "truth sample → bytes" half.
//! - [`odometry`]: GICP scan registration (eq. 13–19) and the odometer, on its own thread.
//! - [`fusion`]: the localizer — the frame of eq. 12, the paper's switch, our filter, the GNSS/INS
//!   comparison; NavPose out.
//! - [`nav`]: the navigation core every way of running the vehicle drives (`run`, `replay`,
//!   `experiment`): the decoders, the odometer's schedule, the navigator (the localizer's pose into the
//!   tracker at 4 Hz, row ends back), what a run records, what it shows of itself (the Foxglove
//!   messages), and the daemon's supervisor.
//! - [`control`]: kinematics (eq. 20–24), routes with their lanes and turns, the PID tracker (eq. 25–28).
//! - [`eval`]: the paper's metrics, report files and plots.
//! - [`config`]: the vehicle's configuration, assembled from each module's section.
//! - [`daemon`]: `run` (the process on the vehicle: tokio, the device threads, its notifications to
//!   systemd, its view for Foxglove) and `replay`, both on [`nav::core::NavCore`].
//! - [`sim`]: the simulated orchard — world, vehicle, and what the device twins see of them.
//!
//! # Layering
//!
//! A module may use the modules its row lists, nothing else (`tests/integration/layering.rs` reads this table
//! and every `crate::` path in `src/`, and fails on any other; the binary — `main.rs`, `cli.rs`,
//! `cmd/`, `exit.rs` — may use all of the library, and keeps a table of its own in `main.rs`):
//!
//! | module | may use |
//! |---|---|
//! | `time` | — |
//! | `geo` | text |
//! | `text` | — |
//! | `validate` | text |
//! | `msg` | time, geo |
//! | `vehicle` | text, validate |
//! | `record` | time, text, msg |
//! | `gnss` | time, geo, text, validate, msg, record |
//! | `lidar` | time, text, validate, msg, record |
//! | `motor` | time, text, validate, msg |
//! | `odometry` | time, text, validate, msg |
//! | `control` | time, geo, text, validate, msg, vehicle |
//! | `fusion` | time, geo, text, validate, msg, vehicle |
//! | `eval` | time, geo, text, msg, record, control |
//! | `nav` | time, geo, text, validate, msg, vehicle, record, gnss, lidar, odometry, control, fusion, config |
//! | `config` | geo, text, validate, vehicle, gnss, lidar, motor, odometry, control, fusion |
//! | `sim` | time, geo, text, validate, msg, vehicle, record, gnss, lidar, motor, odometry, control, fusion, nav, eval, config |
//! | `daemon` | time, geo, text, validate, msg, vehicle, record, gnss, lidar, motor, odometry, control, fusion, nav, eval, config |
//!
//! The core — the codecs, the recordings' formats, the odometer, the localizer, the navigator, the
//! tracker, the metrics: everything in `geo`, `msg`, `vehicle`, `record`, `gnss`, `lidar`, `motor`,
//! `odometry`, `control`, `fusion`, `nav` and `eval` — opens no file, port or socket, reads no clock,
//! sleeps, spawns and starts nothing. These adapter files are
//! the exceptions, each the thin edge of its device (the same test holds it):
//!
//! | adapter | what it does |
//! |---|---|
//! | `gnss/reader.rs` | the receiver's serial port, reconnects |
//! | `lidar/receiver.rs` | the LiDAR's UDP sockets |
//! | `lidar/files.rs` | capture and angle files by path |
//! | `motor/driver.rs` | the driver adapter on its transport and clock |
//! | `motor/link.rs` | request/answer over a transport, with its read deadline |
//! | `motor/port.rs` | serial ports, SLCAN, the dry-run logger |
//! | `motor/socketcan.rs` | SocketCAN |
//! | `motor/sim.rs` | the driver twin's serving loops and pseudo-terminal thread (the twins themselves, `motor/twin/`, are pure) |
//! | `odometry/worker.rs` | the odometer's thread |
//! | `odometry/pool.rs` | the odometer's and `align`'s persistent thread pool |
//! | `odometry/files.rs` | cloud files by path |
//! | `control/files.rs` | route files by path |
//! | `record/atomic.rs` | outputs written beside their place and renamed into it |
//! | `record/manifest.rs` | a recording folder's manifest (its time base) by path |
//! | `eval/report.rs` | the experiment's report files |
//! | `daemon/view.rs` | the MCAP file and the live WebSocket view (their threads) |

pub mod config;
pub mod control;
pub mod daemon;
pub mod eval;
pub mod fusion;
pub mod geo;
pub mod gnss;
pub mod lidar;
pub mod motor;
pub mod msg;
pub mod nav;
pub mod odometry;
pub mod record;
pub mod sim;
pub mod text;
pub mod time;
pub mod validate;
pub mod vehicle;
