//! The UR5e link against a loopback test server that speaks RTDE (the handshake, the output
//! and input recipes, data packages) and the Dashboard protocol, as a UR controller does:
//! connect, read state, stream a motion, stop, lose the connection mid-motion.

use std::io::{BufRead, BufReader, Write};
use std::net::TcpListener;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use studio::dispatch::ur::{self, kind, Ur5eLink};
use studio::dispatch::{AuditLog, DispatchFlow, PlanRequest, RobotLink, Stage};

#[derive(Default)]
struct Seen {
    /// Every input data package: (speed, moving).
    inputs: Vec<([f64; 6], bool)>,
    dashboard: Vec<String>,
    handshake: Vec<u8>,
}

struct FakeUr {
    rtde_port: u16,
    dash_port: u16,
    seen: Arc<Mutex<Seen>>,
    arm: Arc<Mutex<Arm>>,
}

/// The arm of the fake controller: pose, commanded tool speed, controller clock.
#[derive(Clone, Copy)]
struct Arm {
    pose: [f64; 6],
    speed: [f64; 6],
    moving: bool,
    clock: f64,
    /// The fraction of the commanded speed the arm achieves (1: an ideal arm).
    gain: f64,
}

/// A fake controller, as a UR's RTDE server behaves: after START it streams the state at the
/// 125 Hz the client asked for, and the arm moves with the last commanded tool speed in real
/// time until the next command; after `drop_after` input packages the connection closes.
fn fake_ur(start: [f64; 6], remote: bool, drop_after: Option<usize>) -> FakeUr {
    let rtde = TcpListener::bind("127.0.0.1:0").unwrap();
    let dash = TcpListener::bind("127.0.0.1:0").unwrap();
    let (rtde_port, dash_port) = (rtde.local_addr().unwrap().port(), dash.local_addr().unwrap().port());
    let seen = Arc::new(Mutex::new(Seen::default()));
    let arm = Arc::new(Mutex::new(Arm { pose: start, speed: [0.0; 6], moving: false, clock: 0.0, gain: 1.0 }));
    let s = seen.clone();
    let a = arm.clone();
    std::thread::spawn(move || {
        let Ok((mut c, _)) = rtde.accept() else { return };
        let closed = Arc::new(AtomicBool::new(false));
        let state = |arm: &Arm| {
            let mut p = vec![1u8];
            p.extend(arm.clock.to_be_bytes());
            for v in arm.pose {
                p.extend(v.to_be_bytes());
            }
            p.extend(ur::ROBOT_MODE_RUNNING.to_be_bytes());
            p.extend(ur::SAFETY_MODE_NORMAL.to_be_bytes());
            p.extend(1u32.to_be_bytes());
            p
        };
        loop {
            let Ok((t, p)) = ur::read_packet(&mut c) else {
                closed.store(true, Ordering::SeqCst);
                return;
            };
            match t {
                kind::REQUEST_PROTOCOL_VERSION => {
                    s.lock().unwrap().handshake.push(t);
                    assert_eq!(p, 2u16.to_be_bytes());
                    ur::write_packet(&mut c, t, &[1]).unwrap();
                }
                kind::SETUP_OUTPUTS => {
                    s.lock().unwrap().handshake.push(t);
                    assert_eq!(f64::from_be_bytes(p[..8].try_into().unwrap()), 125.0);
                    assert_eq!(&p[8..], ur::OUTPUTS.as_bytes());
                    let mut r = vec![1u8];
                    r.extend(ur::OUTPUT_TYPES.as_bytes());
                    ur::write_packet(&mut c, t, &r).unwrap();
                }
                kind::SETUP_INPUTS => {
                    s.lock().unwrap().handshake.push(t);
                    let mut r = vec![2u8];
                    r.extend(ur::INPUT_TYPES.as_bytes());
                    ur::write_packet(&mut c, t, &r).unwrap();
                }
                kind::START => {
                    s.lock().unwrap().handshake.push(t);
                    ur::write_packet(&mut c, kind::TEXT_MESSAGE, b"synchronization started").unwrap();
                    ur::write_packet(&mut c, t, &[1]).unwrap();
                    // The 125 Hz stream: the arm integrates its speed every 8 ms and reports.
                    let (mut w, a, closed) = (c.try_clone().unwrap(), a.clone(), closed.clone());
                    std::thread::spawn(move || {
                        let dt = 1.0 / 125.0;
                        let mut last = std::time::Instant::now();
                        while !closed.load(Ordering::SeqCst) {
                            let pkg = {
                                let mut arm = a.lock().unwrap();
                                let elapsed = last.elapsed().as_secs_f64();
                                last = std::time::Instant::now();
                                if arm.moving {
                                    for i in 0..3 {
                                        arm.pose[i] += arm.gain * arm.speed[i] * elapsed;
                                    }
                                }
                                arm.clock += dt;
                                state(&arm)
                            };
                            if ur::write_packet(&mut w, kind::DATA_PACKAGE, &pkg).is_err() {
                                return;
                            }
                            std::thread::sleep(Duration::from_secs_f64(dt));
                        }
                    });
                }
                kind::DATA_PACKAGE => {
                    assert_eq!(p[0], 2, "the input recipe id");
                    let v: [f64; 6] = std::array::from_fn(|i| f64::from_be_bytes(p[1 + 8 * i..9 + 8 * i].try_into().unwrap()));
                    let moving = i32::from_be_bytes(p[49..53].try_into().unwrap()) == 1;
                    let n = {
                        let mut g = s.lock().unwrap();
                        g.inputs.push((v, moving));
                        g.inputs.len()
                    };
                    if drop_after == Some(n) {
                        closed.store(true, Ordering::SeqCst);
                        let _ = c.shutdown(std::net::Shutdown::Both);
                        return;
                    }
                    let mut arm = a.lock().unwrap();
                    arm.speed = v;
                    arm.moving = moving;
                }
                _ => {}
            }
        }
    });
    let s = seen.clone();
    std::thread::spawn(move || {
        let Ok((c, _)) = dash.accept() else { return };
        let mut w = c.try_clone().unwrap();
        writeln!(w, "Connected: Universal Robots Dashboard Server").unwrap();
        for line in BufReader::new(c).lines() {
            let Ok(line) = line else { return };
            s.lock().unwrap().dashboard.push(line.clone());
            let answer = match line.as_str() {
                "is in remote control" => remote.to_string(),
                "robotmode" => "Robotmode: RUNNING".into(),
                "safetystatus" => "Safetystatus: NORMAL".into(),
                "stop" => "Stopped".into(),
                other => format!("could not understand: '{other}'"),
            };
            if writeln!(w, "{answer}").is_err() {
                return;
            }
        }
    });
    FakeUr { rtde_port, dash_port, seen, arm }
}

fn request() -> PlanRequest {
    let plan = dexdiff_core::PlanTuple::new(dexdiff_core::Direction::Right, "book", dexdiff_core::Structure::Edge);
    PlanRequest {
        scenario: "basic".into(),
        seed: 1,
        sentence: dexdiff_planner::canonical_sentence(&plan),
        plan,
        controller: studio::jobs::sim::SimPolicy::Expert,
        checkpoint: None,
        target_return: None,
    }
}

/// An approved flow and the arm's start pose matching its preview.
fn approved(log: &AuditLog) -> (DispatchFlow, [f64; 6]) {
    let mut f = DispatchFlow::propose(log, request(), "planner", "oracle").unwrap();
    let p = f.preview(log, "olga").unwrap().clone();
    f.approve(log, "olga", &f.request.hash(), &p.hash()).unwrap();
    let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        p.start.tcp_quat[0],
        p.start.tcp_quat[1],
        p.start.tcp_quat[2],
        p.start.tcp_quat[3],
    ));
    let r = q.scaled_axis();
    (f, [p.start.tcp_pos[0], p.start.tcp_pos[1], p.start.tcp_pos[2], r.x, r.y, r.z])
}

/// What the fake has read, once `done` holds: its reader threads may still be taking in the
/// link's last packages when `dispatch` returns (more so on a busy machine).
fn seen_once(fake: &FakeUr, done: impl Fn(&Seen) -> bool) -> std::sync::MutexGuard<'_, Seen> {
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    loop {
        let seen = fake.seen.lock().unwrap();
        if done(&seen) || std::time::Instant::now() > deadline {
            return seen;
        }
        drop(seen);
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The link has sent its stop: a zero speed, not moving, and the Dashboard's `stop`.
fn stopped(seen: &Seen) -> bool {
    seen.inputs.last().is_some_and(|x| x == &([0.0; 6], false)) && seen.dashboard.last().is_some_and(|d| d == "stop")
}

fn connect(fake: &FakeUr) -> anyhow::Result<Ur5eLink> {
    Ur5eLink::connect("127.0.0.1", fake.rtde_port, fake.dash_port, Duration::from_secs(5))
}

#[test]
fn it_connects_reads_the_state_and_refuses_without_remote_control() {
    let start = [0.4, -0.1, 0.3, 0.0, 3.14, 0.0];
    let fake = fake_ur(start, true, None);
    let mut link = connect(&fake).unwrap();
    assert_eq!(fake.seen.lock().unwrap().handshake, [b'V', b'O', b'I', b'S'], "protocol version, outputs, inputs, start");
    let s = link.state().unwrap();
    assert_eq!(s.tcp_pose, start);
    assert_eq!((s.robot_mode, s.safety_mode), (ur::ROBOT_MODE_RUNNING, ur::SAFETY_MODE_NORMAL));
    assert_eq!(fake.seen.lock().unwrap().dashboard, ["is in remote control", "robotmode", "safetystatus"]);
    let local = fake_ur(start, false, None);
    let e = connect(&local).err().unwrap().to_string();
    assert!(e.contains("not in remote control"), "{e}");
    assert!(local.seen.lock().unwrap().handshake.is_empty(), "no RTDE session without remote control");
}

#[test]
fn the_state_read_is_the_newest_of_the_125_hz_stream() {
    let fake = fake_ur([0.4, -0.1, 0.3, 0.0, 3.14, 0.0], true, None);
    let mut link = connect(&fake).unwrap();
    // A client busy for 300 ms finds ~37 packages waiting; it must not act on the oldest.
    std::thread::sleep(Duration::from_millis(300));
    let s = link.state().unwrap();
    let now = fake.arm.lock().unwrap().clock;
    assert!(now >= 0.25, "the stream ran: controller clock {now}");
    assert!(now - s.timestamp <= 0.02, "read the state of t = {} s while the controller is at {now} s", s.timestamp);
}

#[test]
fn an_approved_plan_streams_within_the_limits_and_ends_stopped() {
    let log = AuditLog::memory().unwrap();
    let (mut flow, start) = approved(&log);
    let fake = fake_ur(start, true, None);
    let mut link = connect(&fake).unwrap();
    let r = flow.dispatch(&log, "olga", &mut link, &AtomicBool::new(false), &mut |_, _| {}).unwrap();
    assert_eq!(flow.stage, Stage::Done, "{r:?}");
    assert!(r.responses.iter().any(|m| m.contains("close-and-lift was not sent")), "no gripper: the lift is not streamed: {r:?}");
    let seen = seen_once(&fake, stopped);
    let moving: Vec<_> = seen.inputs.iter().filter(|x| x.1).collect();
    assert!(moving.len() >= 30, "the motion was streamed: {} packages", moving.len());
    for (v, _) in &moving {
        let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        assert!(speed <= link.limits.max_speed + 1e-9, "{speed} m/s");
    }
    assert!(moving.iter().any(|(v, _)| v[1] > 0.01), "the push to the right moves the tool along +y");
    assert_eq!(seen.inputs.last().unwrap(), &([0.0; 6], false), "the last command stops the arm");
    assert_eq!(seen.dashboard.last().unwrap(), "stop");
    assert!(link.is_stopped());
}

#[test]
fn a_sluggish_arm_is_steered_back_onto_the_twin_instead_of_drifting() {
    // An arm that achieves 80% of each commanded speed: speeds aimed from where the arm is
    // keep it on the twin's path; speeds copied from the twin's motion would fall behind.
    let log = AuditLog::memory().unwrap();
    let (mut flow, start) = approved(&log);
    let fake = fake_ur(start, true, None);
    fake.arm.lock().unwrap().gain = 0.8;
    let mut link = connect(&fake).unwrap();
    let r = flow.dispatch(&log, "olga", &mut link, &AtomicBool::new(false), &mut |_, _| {}).unwrap();
    assert_eq!(flow.stage, Stage::Done, "{r:?}");
}

#[test]
fn a_stop_mid_motion_stops_the_arm_and_the_log_is_complete() {
    let log = AuditLog::memory().unwrap();
    let (mut flow, start) = approved(&log);
    let fake = fake_ur(start, true, None);
    let mut link = connect(&fake).unwrap();
    let stop = AtomicBool::new(false);
    let r = flow
        .dispatch(&log, "olga", &mut link, &stop, &mut |step, _| {
            if step == 6 {
                stop.store(true, Ordering::SeqCst);
            }
        })
        .unwrap();
    assert!(r.stopped && r.steps == 6, "{r:?}");
    assert_eq!(flow.stage, Stage::Stopped);
    let seen = seen_once(&fake, stopped);
    assert_eq!(seen.inputs.len(), 7, "6 motion commands and the stop");
    assert_eq!(seen.inputs.last().unwrap(), &([0.0; 6], false));
    assert_eq!(seen.dashboard.last().unwrap(), "stop");
    let ev: Vec<String> = log.entries(Some(&flow.id)).unwrap().into_iter().map(|e| e.event).collect();
    assert_eq!(ev, ["proposed", "previewed", "approved", "start-check", "dispatched", "stopped"]);
}

#[test]
fn a_lost_connection_mid_motion_stops_the_link_and_nothing_more_is_sent() {
    let log = AuditLog::memory().unwrap();
    let (mut flow, start) = approved(&log);
    let fake = fake_ur(start, true, Some(4));
    let mut link = connect(&fake).unwrap();
    let e = flow.dispatch(&log, "olga", &mut link, &AtomicBool::new(false), &mut |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("connection to the UR5e lost"), "{e}");
    assert_eq!(flow.stage, Stage::Failed);
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(fake.seen.lock().unwrap().inputs.len(), 4, "nothing is sent after the connection dropped");
    assert_eq!(link.sent, 4);
    assert!(link.is_stopped());
    let last = log.entries(Some(&flow.id)).unwrap().pop().unwrap();
    assert_eq!(last.event, "failed");
    assert!(last.detail["error"].as_str().unwrap().contains("lost"));
}

#[test]
fn a_drifted_arm_is_refused_before_any_motion() {
    let log = AuditLog::memory().unwrap();
    let (mut flow, mut start) = approved(&log);
    start[0] += 0.05;
    let fake = fake_ur(start, true, None);
    let mut link = connect(&fake).unwrap();
    let e = flow.dispatch(&log, "olga", &mut link, &AtomicBool::new(false), &mut |_, _| {}).unwrap_err();
    assert!(e.to_string().contains("drifted"), "{e}");
    assert!(fake.seen.lock().unwrap().inputs.is_empty(), "no motion command was sent");
    let _ = link.name();
}
