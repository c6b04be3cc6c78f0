//! The tracker process: the overhead camera and the followers' range sensors. It captures the
//! plant's true state on the camera's ticks, adds seeded Gaussian noise and dropouts, estimates
//! velocity, holds each frame in a delay line for the latency (in simulated time), then hands
//! every robot its pose and every follower its view of the followers within R_d.

use common::doorbell::Rang;
use common::ipc::{self, ctx, Svc};
use common::messages::*;
use common::process::{RunContext, RunError};
use common::scenario::{CameraSchedule, ClockMode, Scenario, VelocityMode};
use common::wake::{self, source, Ringer, Waker};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::collections::VecDeque;
use std::path::Path;

/// One robot as the camera measured it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    pub q: [f64; 2],
    pub v: [f64; 2],
    /// false when the frame missed this robot.
    pub seen: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub number: u64,
    pub t_capture: f64,
    pub robots: Vec<Measurement>,
    /// Per follower (index = robot id, 0 unused): q_i − q_j of followers within R_d.
    pub neighbours: Vec<Vec<[f64; 2]>>,
}

impl Frame {
    /// Follower `i`'s range-sensor view of this frame, stamped `stamp`: the nearest
    /// `MAX_NEIGHBOURS` offsets in its message, and how many more did not fit.
    pub fn view_of(&self, i: usize, stamp: u64) -> Neighbours {
        let rel = self.neighbours.get(i).map_or(&[][..], Vec::as_slice);
        let mut msg = Neighbours {
            frame: self.number,
            stamp_ns: stamp,
            robot: i as u32,
            count: rel.len().min(MAX_NEIGHBOURS) as u32,
            overflow: rel.len().saturating_sub(MAX_NEIGHBOURS) as u32,
            valid: 1,
            ..Default::default()
        };
        for (slot, d) in msg.rel.iter_mut().zip(rel.iter()) {
            *slot = *d;
        }
        msg
    }
}

/// Words of a robot's noise stream reserved for one frame. A frame draws three numbers (the
/// dropout and two Gaussians, about 6 words; the Gaussian sampler rejects rarely), so one
/// frame's draws never reach into the next frame's words.
const WORDS_PER_FRAME: u128 = 64;

/// The camera model, free of I/O so that it can be tested and replayed.
pub struct Camera {
    /// One noise stream per robot (ChaCha stream 2 + robot of the scenario's seed; stream 1
    /// seeds the start box), positioned by frame number. So the noise of (seed, frame, robot)
    /// is the same whenever it is drawn: a restarted tracker continues the stream, and one
    /// robot's dropout never shifts another's noise.
    streams: Vec<rand_chacha::ChaCha8Rng>,
    noise: Normal<f64>,
    dropout: f64,
    /// No noise and no dropouts: the stream is not drawn from.
    perfect: bool,
    velocity: VelocityMode,
    sensing_range: f64,
    last_seen: Vec<Option<([f64; 2], f64)>>,
    pub schedule: CameraSchedule,
    queue: VecDeque<Frame>,
}

impl Camera {
    pub fn new<C>(s: &Scenario<C>) -> Result<Self, RunError> {
        let streams = (0..s.robot_count())
            .map(|i| {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed);
                rng.set_stream(2 + i as u64);
                rng
            })
            .collect();
        Ok(Camera {
            streams,
            noise: Normal::new(0.0, s.tracker.noise_std).map_err(|e| {
                common::scenario::ScenarioError::Invalid {
                    field: "tracker.noise_std".into(),
                    message: e.to_string(),
                }
            })?,
            dropout: s.tracker.dropout,
            perfect: s.tracker.noise_std == 0.0 && s.tracker.dropout == 0.0,
            velocity: s.tracker.velocity,
            sensing_range: s.barrier.sensing_range,
            last_seen: vec![None; s.robot_count()],
            schedule: s.camera(),
            queue: VecDeque::new(),
        })
    }

    /// Captures the state of `tick` into the delay line.
    pub fn capture(&mut self, tick: u64, t: f64, truth: &[RobotState]) {
        let number = tick / self.schedule.decimation;
        let mut robots = Vec::with_capacity(truth.len());
        for (i, r) in truth.iter().enumerate() {
            let Some(rng) = self.streams.get_mut(i) else {
                // More robots in plant/state than in the scenario: the tracker checks the count
                // before it captures, so this is unreachable; such a robot is not seen.
                robots.push(Measurement {
                    q: r.q,
                    v: r.v,
                    seen: false,
                });
                continue;
            };
            // A perfect camera draws nothing: seeking and drawing cost more than the rest of
            // the frame, and they would change nothing.
            let (missed, q) = if self.perfect {
                (false, r.q)
            } else {
                rng.set_word_pos(number as u128 * WORDS_PER_FRAME);
                let missed = rng.gen::<f64>() < self.dropout;
                let nx = self.noise.sample(rng);
                let ny = self.noise.sample(rng);
                (missed, [r.q[0] + nx, r.q[1] + ny])
            };
            let (v, known) = match self.velocity {
                VelocityMode::Ideal => (r.v, true),
                VelocityMode::Difference => match self.last_seen.get(i).copied().flatten() {
                    Some((q0, t0)) if t > t0 => {
                        ([(q[0] - q0[0]) / (t - t0), (q[1] - q0[1]) / (t - t0)], true)
                    }
                    // Robots start at rest, so the first frame of a run knows v = 0. A robot
                    // first seen later (after a tracker restart, or dropped out since the
                    // start) has one position and no difference: it is not reported this frame
                    // rather than reported at rest.
                    _ => ([0.0, 0.0], t == 0.0),
                },
            };
            if !missed {
                if let Some(slot) = self.last_seen.get_mut(i) {
                    *slot = Some((q, t));
                }
            }
            robots.push(Measurement {
                q,
                v,
                seen: !missed && known,
            });
        }
        // Range sensing is on board: it sees every follower within R_d, whatever the camera missed.
        let r2 = self.sensing_range * self.sensing_range;
        let mut neighbours = vec![Vec::new(); robots.len()];
        for i in 1..robots.len() {
            for j in 1..robots.len() {
                if i == j {
                    continue;
                }
                let d = [
                    robots[i].q[0] - robots[j].q[0],
                    robots[i].q[1] - robots[j].q[1],
                ];
                if d[0] * d[0] + d[1] * d[1] < r2 {
                    neighbours[i].push(d);
                }
            }
        }
        self.queue.push_back(Frame {
            number,
            t_capture: t,
            robots,
            neighbours,
        });
    }

    /// The frame due at `tick`, if any, out of the delay line.
    pub fn due(&mut self, tick: u64) -> Option<Frame> {
        let f = self.schedule.frame_published_at(tick)?;
        while let Some(front) = self.queue.front() {
            if front.number < f {
                self.queue.pop_front();
            } else {
                break;
            }
        }
        if self.queue.front().is_some_and(|x| x.number == f) {
            self.queue.pop_front()
        } else {
            None
        }
    }
}

/// The tracker's ports: what it reads, what it publishes, whom it rings.
struct Ports {
    state: iceoryx2::port::subscriber::Subscriber<Svc, [RobotState], PlantStateHeader>,
    poses: Vec<Publisher<Svc, Pose, ()>>,
    views: Vec<Publisher<Svc, Neighbours, ()>>,
    ack: Publisher<Svc, TrackerAck, ()>,
    plant: Ringer,
    leader: Ringer,
    /// Index = robot id; 0 is the leader's.
    followers: Vec<Ringer>,
}

impl Ports {
    fn open(rc: &RunContext, node: &Node<Svc>) -> Result<Self, RunError> {
        let lim = rc.limits;
        let n = rc.scenario.robot_count();
        let state_svc = ipc::open_plant_state(node, &lim)?;
        let ring = |p: &str| Ringer::open(&rc.wake, node, p);
        Ok(Ports {
            state: ctx(state_svc.subscriber_builder().create(), || {
                "subscriber on plant/state".into()
            })?,
            poses: (0..n)
                .map(|i| common::services::pose(i).publisher(node, &lim))
                .collect::<Result<_, _>>()?,
            views: (1..n)
                .map(|i| common::services::neighbours(i).publisher(node, &lim))
                .collect::<Result<_, _>>()?,
            ack: common::services::tracker_ack().publisher(node, &lim)?,
            plant: ring("plant")?,
            leader: ring("leader")?,
            followers: (0..n)
                .map(|i| ring(&ipc::robot_name(i)))
                .collect::<Result<_, _>>()?,
        })
    }
}

pub fn run(run_dir: &Path) -> Result<(), RunError> {
    let rc = RunContext::open_as(run_dir, common::id::ProcessId::Tracker)?;
    let node = ipc::create_node(&rc.config, "tracker")?;
    let ports = Ports::open(&rc, &node)?;
    let mut tracker = Tracker {
        rc: &rc,
        ports: &ports,
        fleet: ipc::FleetView::open(&node, &rc.limits, rc.scenario.robot_count())?,
        camera: Camera::new(&rc.scenario)?,
        hops: Default::default(),
        overflow_warned: false,
        rang: Rang::default(),
    };
    wake::with_waker(&rc.wake, &node, "tracker", |waker| {
        wake::announce_ready(&rc.wake, &node, ipc::READY_TRACKER)?;
        tracker.fleet.refresh()?;
        tracker.serve(waker)
    })??;
    let _ = tracker.hops.write(run_dir, "tracker");
    tracing::info!("tracker finished");
    Ok(())
}

/// The tracker while it runs.
struct Tracker<'r> {
    rc: &'r RunContext,
    ports: &'r Ports,
    fleet: ipc::FleetView,
    camera: Camera,
    hops: common::latency::HopRecorder,
    overflow_warned: bool,
    /// What has rung and is not handled yet (the station's news waits for the next frame).
    rang: Rang,
}

impl Tracker<'_> {
    fn serve(&mut self, waker: &mut Waker) -> Result<(), RunError> {
        loop {
            waker.wait(1, None, &mut self.rang)?;
            self.rang.clear(source::PLANT);
            if ipc::termination_requested() || self.handle_states(waker)? {
                return Ok(());
            }
        }
    }

    /// Whether the leader runs, as of now: the station rings after every change of
    /// `station/fleet`, possibly while this process was busy, so look at the bell first.
    fn leader_running(&mut self, waker: &mut Waker) -> Result<bool, RunError> {
        waker.take(&mut self.rang)?;
        if self.rang.take(source::STATION) {
            self.fleet.refresh_if_changed()?;
        }
        Ok(self.fleet.is_running(0))
    }

    /// Reads every state the plant published since the last ring, captures, and publishes the
    /// frames due. True once the plant's final state has been read.
    fn handle_states(&mut self, waker: &mut Waker) -> Result<bool, RunError> {
        let n = self.rc.scenario.robot_count();
        let mut finished = false;
        while let Some(sample) = ctx(self.ports.state.receive(), || {
            "receiving plant/state".into()
        })? {
            let h = *sample.user_header();
            // Only the states the tracker was woken for: the others are the ticks between two
            // frames, read in a batch at the next ring by design, not late.
            if self.camera.schedule.needs_tracker(h.tick) {
                self.hops.record("plant_to_tracker", h.stamp_ns);
            }
            let truth = sample.payload();
            let usable = truth.len() == n && truth.iter().all(|r| all_finite(&[r.q, r.v]));
            if !usable {
                tracing::warn!(
                    tick = h.tick,
                    robots = truth.len(),
                    "plant/state is malformed or not finite; no frame from it"
                );
            }
            let mut published = NO_FRAME;
            if usable {
                if self.camera.schedule.is_capture(h.tick) {
                    self.camera.capture(h.tick, h.t, truth);
                }
                if let Some(frame) = self.camera.due(h.tick) {
                    // The fleet as of this very tick: a pause before it may have killed the
                    // leader.
                    let leader_down = !self.leader_running(waker)?;
                    publish_frame(&frame, self.ports, leader_down, &mut self.overflow_warned)?;
                    published = frame.number;
                }
            }
            if self.rc.scenario.clock == ClockMode::Lockstep
                && self.camera.schedule.needs_tracker(h.tick)
            {
                acknowledge(self.ports, &self.camera.schedule, h.tick, published)?;
            }
            finished |= h.finished != 0;
        }
        Ok(finished)
    }
}

/// Answers a lockstep tick with the frame really published then, when the plant must read it:
/// a capture alone, or a frame that could not be published (a restarted tracker has none of
/// the frames captured before it started). A frame published as scheduled is acknowledged by
/// the robots' answers to it.
fn acknowledge(
    ports: &Ports,
    schedule: &CameraSchedule,
    tick: u64,
    published: u64,
) -> Result<(), RunError> {
    if schedule.frame_published_at(tick) == Some(published) {
        return Ok(());
    }
    ctx(
        ports.ack.send_copy(TrackerAck {
            tick,
            frame: published,
        }),
        || "sending tracker/ack".into(),
    )?;
    ports.plant.ring_urgent(source::TRACKER)?;
    Ok(())
}

fn publish_frame(
    frame: &Frame,
    ports: &Ports,
    leader_down: bool,
    overflow_warned: &mut bool,
) -> Result<(), RunError> {
    let stamp = monotonic_ns();
    // The view first: a follower woken for its frame finds the view of the same frame waiting.
    for (k, view) in ports.views.iter().enumerate() {
        let i = k + 1;
        let msg = frame.view_of(i, stamp);
        if msg.overflow > 0 && !*overflow_warned {
            tracing::warn!(
                robot = i,
                overflow = msg.overflow,
                "more neighbours within R_d than the view holds"
            );
            *overflow_warned = true;
        }
        ctx(view.send_copy(msg), || {
            format!("sending robot/{i}/neighbours")
        })?;
    }
    // Followers' poses go out before the leader's, without a ring: a follower is woken by the
    // leader's broadcast of this frame, which can only come after its own pose is in its queue.
    // One wake-up per follower and frame instead of two. When the leader is down no broadcast
    // will come, so the tracker rings the followers itself, for them to notice the silence.
    for (i, publisher) in ports
        .poses
        .iter()
        .enumerate()
        .skip(1)
        .chain(ports.poses.iter().enumerate().take(1))
    {
        let m = frame.robots[i];
        let pose = Pose {
            frame: frame.number,
            t_capture: frame.t_capture,
            stamp_ns: stamp,
            q: m.q,
            v: m.v,
            robot: i as u32,
            valid: m.seen as u32,
        };
        ctx(publisher.send_copy(pose), || {
            format!("sending robot/{i}/pose")
        })?;
        if i == 0 {
            ports.leader.ring(source::TRACKER)?;
        } else if leader_down {
            ports.followers[i].ring(source::TRACKER)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::scenario::Overrides;

    fn scenario(extra: &str) -> Scenario {
        let text = format!(
            "seed = 5\n[plant]\nrate_hz = 100\n[followers]\ncount = 3\nstart = [[0.0, 0.0], [10.0, 0.0], [100.0, 0.0]]\n{extra}"
        );
        Scenario::parse(&text, Path::new("t"), &Overrides::default()).expect("valid")
    }

    fn truth() -> Vec<RobotState> {
        [[50.0, 50.0], [0.0, 0.0], [10.0, 0.0], [100.0, 0.0]]
            .iter()
            .enumerate()
            .map(|(i, q)| RobotState {
                q: *q,
                v: [1.0, 2.0],
                robot: i as u32,
                ..Default::default()
            })
            .collect()
    }

    #[test]
    fn a_perfect_camera_reports_the_truth_on_the_same_tick() {
        let mut c = Camera::new(&scenario("")).expect("camera");
        c.capture(0, 0.0, &truth());
        let f = c.due(0).expect("frame due at once");
        assert_eq!(f.robots[2].q, [10.0, 0.0]);
        assert_eq!(f.robots[2].v, [1.0, 2.0]);
        // followers 1 and 2 are 10 cm apart, inside R_d = 25; follower 3 is alone
        assert_eq!(f.neighbours[1], vec![[-10.0, 0.0]]);
        assert_eq!(f.neighbours[2], vec![[10.0, 0.0]]);
        assert!(f.neighbours[3].is_empty());
    }

    #[test]
    fn latency_delays_frames_in_simulated_time() {
        let mut c =
            Camera::new(&scenario("[tracker]\nrate_hz = 50\nlatency = 0.03\n")).expect("camera");
        c.capture(0, 0.0, &truth());
        assert!(c.due(0).is_none());
        assert!(c.due(2).is_none());
        c.capture(2, 0.02, &truth());
        let f = c.due(3).expect("frame 0 after 3 ticks");
        assert_eq!((f.number, f.t_capture), (0, 0.0));
        assert_eq!(c.due(5).map(|f| f.number), Some(1));
    }

    #[test]
    fn noise_is_seeded_and_gaussian() {
        let s = scenario("[tracker]\nnoise_std = 0.3\n");
        let (mut a, mut b) = (Camera::new(&s).expect("a"), Camera::new(&s).expect("b"));
        let mut errs = vec![];
        for k in 0..2000 {
            a.capture(k, k as f64 * 0.01, &truth());
            b.capture(k, k as f64 * 0.01, &truth());
            let (fa, fb) = (a.due(k).expect("a"), b.due(k).expect("b"));
            assert_eq!(fa, fb, "same seed, same frames");
            errs.push(fa.robots[0].q[0] - 50.0);
        }
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let std = (errs.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / errs.len() as f64).sqrt();
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((std - 0.3).abs() < 0.03, "std {std}");
    }

    #[test]
    fn dropouts_miss_robots_at_the_configured_rate() {
        let s = scenario("[tracker]\ndropout = 0.2\n");
        let mut c = Camera::new(&s).expect("camera");
        let mut missed = 0;
        for k in 0..5000 {
            c.capture(k, k as f64 * 0.01, &truth());
            missed += c
                .due(k)
                .expect("frame")
                .robots
                .iter()
                .filter(|m| !m.seen)
                .count();
        }
        let rate = missed as f64 / 20000.0;
        assert!((rate - 0.2).abs() < 0.02, "rate {rate}");
    }

    #[test]
    fn velocity_by_differences_follows_the_measured_motion() {
        let s = scenario("[tracker]\nvelocity = \"difference\"\n");
        let mut c = Camera::new(&s).expect("camera");
        let mut t = truth();
        c.capture(0, 0.0, &t);
        assert_eq!(c.due(0).expect("f0").robots[0].v, [0.0, 0.0]);
        t[0].q = [50.5, 49.0];
        c.capture(1, 0.01, &t);
        let v = c.due(1).expect("f1").robots[0].v;
        assert!(
            (v[0] - 50.0).abs() < 1e-9 && (v[1] + 100.0).abs() < 1e-9,
            "{v:?}"
        );
    }

    #[test]
    fn a_restarted_camera_continues_the_noise_stream() {
        let s = scenario("[tracker]\nnoise_std = 0.3\ndropout = 0.2\n");
        let mut first = Camera::new(&s).expect("first");
        let mut frames = vec![];
        for k in 0..50 {
            first.capture(k, k as f64 * 0.01, &truth());
            frames.push(first.due(k).expect("frame"));
        }
        // A tracker started at frame 20 measures what the first one did from there on.
        let mut restarted = Camera::new(&s).expect("restarted");
        for k in 20..50 {
            restarted.capture(k, k as f64 * 0.01, &truth());
            assert_eq!(
                restarted.due(k).expect("frame"),
                frames[k as usize],
                "frame {k}"
            );
        }
        // The noise is keyed by frame and by robot: no two of them repeat a number.
        let mut errors: Vec<f64> = frames
            .iter()
            .flat_map(|f| {
                f.robots
                    .iter()
                    .zip(truth())
                    .map(|(m, r)| m.q[0] - r.q[0])
                    .collect::<Vec<_>>()
            })
            .collect();
        let n = errors.len();
        errors.sort_by(f64::total_cmp);
        errors.dedup();
        assert_eq!(errors.len(), n, "a noise value repeats");
        // Another seed, other noise.
        let mut other = Camera::new(&Scenario { seed: 6, ..s }).expect("other");
        other.capture(0, 0.0, &truth());
        assert_ne!(
            other.due(0).expect("frame").robots[1].q,
            frames[0].robots[1].q
        );
    }

    #[test]
    fn the_noise_of_a_frame_does_not_depend_on_the_frames_captured_before_it() {
        // Capturing every frame or every other one gives frame 10 the same noise.
        let s = scenario("[tracker]\nnoise_std = 0.5\n");
        let (mut every, mut some) = (Camera::new(&s).expect("a"), Camera::new(&s).expect("b"));
        for k in 0..=10 {
            every.capture(k, k as f64 * 0.01, &truth());
            if k % 2 == 0 {
                some.capture(k, k as f64 * 0.01, &truth());
            }
        }
        assert_eq!(every.due(10), some.due(10));
    }

    #[test]
    fn velocity_by_differences_withholds_a_robot_first_seen_after_the_start() {
        // A tracker (re)started at t = 0.07 s has no earlier position: one frame of positions
        // gives no difference, so the robots are not reported rather than reported at rest.
        let s = scenario("[tracker]\nvelocity = \"difference\"\n");
        let mut c = Camera::new(&s).expect("camera");
        let mut t = truth();
        c.capture(7, 0.07, &t);
        let f = c.due(7).expect("frame 7");
        assert!(f.robots.iter().all(|m| !m.seen), "{f:?}");
        t[1].q = [0.3, -0.2];
        c.capture(8, 0.08, &t);
        let f = c.due(8).expect("frame 8");
        assert!(f.robots.iter().all(|m| m.seen));
        let v = f.robots[1].v;
        assert!(
            (v[0] - 30.0).abs() < 1e-9 && (v[1] + 20.0).abs() < 1e-9,
            "{v:?}"
        );
        assert_eq!(f.robots[0].v, [0.0, 0.0], "robot 0 did not move");
    }

    #[test]
    fn the_noise_is_the_documented_function_of_seed_frame_and_robot() {
        // docs/deviations.md: ChaCha8 of the scenario's seed, stream 2 + robot, 64 words per frame; each
        // frame draws the dropout, then the x and the y noise. A client can reproduce it.
        let s = scenario("[tracker]\nnoise_std = 0.3\ndropout = 0.5\n");
        let mut c = Camera::new(&s).expect("camera");
        let noise = Normal::new(0.0, 0.3).expect("normal");
        for k in [0u64, 1, 2, 17, 1000] {
            c.capture(k, k as f64 * 0.01, &truth());
            let f = c.due(k).expect("frame");
            for (i, r) in truth().iter().enumerate() {
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
                rng.set_stream(2 + i as u64);
                rng.set_word_pos(k as u128 * 64);
                let missed = rng.gen::<f64>() < 0.5;
                let (nx, ny) = (noise.sample(&mut rng), noise.sample(&mut rng));
                let m = &f.robots[i];
                assert_eq!(m.seen, !missed, "frame {k}, robot {i}");
                assert_eq!(m.q, [r.q[0] + nx, r.q[1] + ny], "frame {k}, robot {i}");
            }
        }
    }

    #[test]
    fn the_range_view_holds_the_followers_strictly_within_r_d_off_the_axes() {
        // Followers at (0, 0), (12, 9) (15 cm away) and (−15, −20) (25 cm = R_d exactly from
        // the first): q_i − q_j both ways, and R_d itself is outside.
        let s = scenario("");
        let mut c = Camera::new(&s).expect("camera");
        let mut t = truth();
        t[1].q = [0.0, 0.0];
        t[2].q = [12.0, 9.0];
        t[3].q = [-15.0, -20.0];
        c.capture(0, 0.0, &t);
        let f = c.due(0).expect("frame");
        assert_eq!(f.neighbours[1], vec![[-12.0, -9.0]]);
        assert_eq!(f.neighbours[2], vec![[12.0, 9.0]]);
        assert!(f.neighbours[3].is_empty(), "{:?}", f.neighbours[3]);
        assert!(f.neighbours[0].is_empty(), "the leader has no view");
    }

    #[test]
    fn a_frame_due_later_drops_the_older_ones_still_queued() {
        // A frame that was never taken out (its tick's state was unusable) is stale once a
        // later frame is due.
        let s = scenario("");
        let mut c = Camera::new(&s).expect("camera");
        c.capture(0, 0.0, &truth());
        c.capture(1, 0.01, &truth());
        assert_eq!(c.due(1).map(|f| f.number), Some(1));
        assert_eq!(c.due(0), None, "frame 0 was dropped");
        assert_eq!(c.due(1), None, "frame 1 was taken");
    }

    #[test]
    fn velocity_by_differences_needs_time_between_sightings() {
        // The same tick captured twice: no time passed, so no difference, not an infinite one.
        let s = scenario("[tracker]\nvelocity = \"difference\"\n");
        let mut c = Camera::new(&s).expect("camera");
        c.capture(0, 0.0, &truth());
        c.capture(3, 0.03, &truth());
        c.capture(3, 0.03, &truth());
        let first = c.due(3).expect("frame 3");
        assert!(first.robots.iter().all(|m| m.seen), "{first:?}");
        let again = c.due(3).expect("frame 3 again");
        assert!(
            again.robots.iter().all(|m| !m.seen && m.v == [0.0, 0.0]),
            "{again:?}"
        );
    }

    #[test]
    fn a_view_carries_its_frame_stamp_robot_and_every_neighbour_that_fits() {
        let near: Vec<[f64; 2]> = (0..MAX_NEIGHBOURS + 2)
            .map(|k| [k as f64, -(k as f64)])
            .collect();
        let frame = Frame {
            number: 42,
            t_capture: 0.42,
            robots: vec![],
            neighbours: vec![vec![], vec![[1.5, -2.5], [3.0, 4.0]], near.clone()],
        };
        let v = frame.view_of(1, 777);
        assert_eq!(
            (v.frame, v.stamp_ns, v.robot, v.count, v.overflow, v.valid),
            (42, 777, 1, 2, 0, 1)
        );
        assert_eq!(&v.rel[..2], &[[1.5, -2.5], [3.0, 4.0]]);
        assert!(v.rel[2..].iter().all(|r| *r == [0.0, 0.0]));
        let full = frame.view_of(2, 9);
        assert_eq!(
            (full.robot, full.count, full.overflow),
            (2, MAX_NEIGHBOURS as u32, 2)
        );
        assert_eq!(&full.rel[..], &near[..MAX_NEIGHBOURS]);
        let alone = frame.view_of(3, 9);
        assert_eq!((alone.count, alone.overflow, alone.valid), (0, 0, 1));
    }
}
