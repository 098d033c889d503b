//! A UR5e over its real interfaces, written to Universal Robots' documentation: RTDE (port
//! 30004: a 3-byte header of big-endian size and type, protocol version 2, output and input
//! recipes, data packages) for state and streaming, and the Dashboard server (port 29999,
//! newline-terminated ASCII) for remote-control checks and stop.
//!
//! Motion: the robot runs `assets/ur/dexdiff_speedl.script`, which applies the tool speed in
//! `input_double_register_24..29` with `speedl` while `input_int_register_24` is 1. There is
//! no object perception for the real cell yet, so the policy acts on a simulated twin of the
//! scene and the arm follows the twin's tool motion (mapped into the base frame, limited in
//! workspace and speed); the link stops when the arm lags the twin too far. Each speed is held
//! for one control period before the arm's newest state is compared with the twin. The link
//! drives no gripper: the twin's closing close-and-lift is not sent.

use super::flow::PlanRequest;
use super::robot::{load_policy, ExecutionReport, RobotLink, StartState};
use crate::jobs::sim::Actor;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

pub const RTDE_PORT: u16 = 30004;
pub const DASHBOARD_PORT: u16 = 29999;

/// RTDE package types (ASCII letters).
pub mod kind {
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    pub const TEXT_MESSAGE: u8 = b'M';
    pub const DATA_PACKAGE: u8 = b'U';
    pub const SETUP_OUTPUTS: u8 = b'O';
    pub const SETUP_INPUTS: u8 = b'I';
    pub const START: u8 = b'S';
    pub const PAUSE: u8 = b'P';
}

pub const OUTPUTS: &str = "timestamp,actual_TCP_pose,robot_mode,safety_mode,runtime_state";
pub const OUTPUT_TYPES: &str = "DOUBLE,VECTOR6D,INT32,INT32,UINT32";
pub const INPUTS: &str = "input_double_register_24,input_double_register_25,input_double_register_26,input_double_register_27,input_double_register_28,input_double_register_29,input_int_register_24";
pub const INPUT_TYPES: &str = "DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,DOUBLE,INT32";

pub fn write_packet(w: &mut impl Write, kind: u8, payload: &[u8]) -> std::io::Result<()> {
    let size = (3 + payload.len()) as u16;
    let mut buf = Vec::with_capacity(size as usize);
    buf.extend(size.to_be_bytes());
    buf.push(kind);
    buf.extend(payload);
    w.write_all(&buf)?;
    w.flush()
}

pub fn read_packet(r: &mut impl Read) -> std::io::Result<(u8, Vec<u8>)> {
    let mut head = [0u8; 3];
    r.read_exact(&mut head)?;
    let size = packet_size(&head)?;
    let mut payload = vec![0u8; size - 3];
    r.read_exact(&mut payload)?;
    Ok((head[2], payload))
}

fn packet_size(head: &[u8]) -> std::io::Result<usize> {
    let size = u16::from_be_bytes([head[0], head[1]]) as usize;
    if size < 3 {
        return Err(std::io::Error::new(std::io::ErrorKind::InvalidData, format!("RTDE package of size {size}")));
    }
    Ok(size)
}

/// Takes one whole package off the front of `buf`, if all of it has arrived.
pub fn take_packet(buf: &mut Vec<u8>) -> std::io::Result<Option<(u8, Vec<u8>)>> {
    if buf.len() < 3 {
        return Ok(None);
    }
    let size = packet_size(buf)?;
    if buf.len() < size {
        return Ok(None);
    }
    let packet = (buf[2], buf[3..size].to_vec());
    buf.drain(..size);
    Ok(Some(packet))
}

/// The robot state read over RTDE.
#[derive(Debug, Clone, PartialEq)]
pub struct UrState {
    pub timestamp: f64,
    /// x, y, z (m) and a rotation vector (rad), base frame.
    pub tcp_pose: [f64; 6],
    pub robot_mode: i32,
    pub safety_mode: i32,
    pub runtime_state: u32,
}

/// UR's robot_mode 7 = RUNNING; safety_mode 1 = NORMAL.
pub const ROBOT_MODE_RUNNING: i32 = 7;
pub const SAFETY_MODE_NORMAL: i32 = 1;

pub fn parse_state(p: &[u8]) -> std::io::Result<UrState> {
    let bad = || std::io::Error::new(std::io::ErrorKind::InvalidData, format!("RTDE data package of {} bytes, expected 1 + 8 + 48 + 4 + 4 + 4", p.len()));
    if p.len() != 1 + 8 + 48 + 12 {
        return Err(bad());
    }
    let f = |i: usize| f64::from_be_bytes(p[i..i + 8].try_into().unwrap());
    let mut tcp = [0.0; 6];
    for (k, v) in tcp.iter_mut().enumerate() {
        *v = f(9 + 8 * k);
    }
    Ok(UrState {
        timestamp: f(1),
        tcp_pose: tcp,
        robot_mode: i32::from_be_bytes(p[57..61].try_into().unwrap()),
        safety_mode: i32::from_be_bytes(p[61..65].try_into().unwrap()),
        runtime_state: u32::from_be_bytes(p[65..69].try_into().unwrap()),
    })
}

/// The RTDE client: handshake, recipes, state, inputs.
pub struct Rtde {
    stream: TcpStream,
    /// Bytes received and not yet taken as a package (a read can end inside one).
    pending: Vec<u8>,
    output_recipe: u8,
    input_recipe: u8,
    pub messages: Vec<String>,
}

fn proto(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("RTDE: {e}")
}

impl Rtde {
    pub fn connect(host: &str, port: u16, timeout: Duration) -> anyhow::Result<Self> {
        let addr = std::net::ToSocketAddrs::to_socket_addrs(&(host, port))?.next().ok_or_else(|| anyhow::anyhow!("{host}: no address"))?;
        let stream = TcpStream::connect_timeout(&addr, timeout).map_err(|e| anyhow::anyhow!("RTDE {host}:{port}: {e}"))?;
        stream.set_read_timeout(Some(timeout))?;
        stream.set_nodelay(true)?;
        let mut r = Self { stream, pending: vec![], output_recipe: 0, input_recipe: 0, messages: vec![] };
        let reply = r.request(kind::REQUEST_PROTOCOL_VERSION, &2u16.to_be_bytes())?;
        if reply.first() != Some(&1) {
            anyhow::bail!("RTDE: the controller refused protocol version 2");
        }
        let mut p = 125.0f64.to_be_bytes().to_vec();
        p.extend(OUTPUTS.as_bytes());
        let reply = r.request(kind::SETUP_OUTPUTS, &p)?;
        let types = String::from_utf8_lossy(reply.get(1..).unwrap_or_default()).to_string();
        if types != OUTPUT_TYPES {
            anyhow::bail!("RTDE: output recipe answered '{types}', expected '{OUTPUT_TYPES}' (NOT_FOUND: a variable this controller lacks)");
        }
        r.output_recipe = reply[0];
        let reply = r.request(kind::SETUP_INPUTS, INPUTS.as_bytes())?;
        let types = String::from_utf8_lossy(reply.get(1..).unwrap_or_default()).to_string();
        if types != INPUT_TYPES {
            anyhow::bail!("RTDE: input recipe answered '{types}', expected '{INPUT_TYPES}' (IN_USE: another client holds these registers)");
        }
        r.input_recipe = reply[0];
        let reply = r.request(kind::START, &[])?;
        if reply.first() != Some(&1) {
            anyhow::bail!("RTDE: the controller refused to start the synchronization");
        }
        Ok(r)
    }

    /// Reads what the socket has into `pending`: waits for at least one byte when `wait`,
    /// otherwise takes only what has already arrived. Returns how many bytes came.
    fn receive(&mut self, wait: bool) -> std::io::Result<usize> {
        let mut chunk = [0u8; 4096];
        self.stream.set_nonblocking(!wait)?;
        let read = self.stream.read(&mut chunk);
        self.stream.set_nonblocking(false)?;
        match read {
            Ok(0) => Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, "the controller closed the connection")),
            Ok(n) => {
                self.pending.extend_from_slice(&chunk[..n]);
                Ok(n)
            }
            // Only "nothing yet" when not waiting: a waiting read's WouldBlock is its timeout.
            Err(e) if !wait && e.kind() == std::io::ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(e),
        }
    }

    fn next_packet(&mut self) -> std::io::Result<(u8, Vec<u8>)> {
        loop {
            if let Some(p) = take_packet(&mut self.pending)? {
                return Ok(p);
            }
            self.receive(true)?;
        }
    }

    /// Sends a request and waits for the reply of the same type (text messages are kept).
    fn request(&mut self, k: u8, payload: &[u8]) -> anyhow::Result<Vec<u8>> {
        write_packet(&mut self.stream, k, payload).map_err(proto)?;
        loop {
            let (t, p) = self.next_packet().map_err(proto)?;
            if t == k {
                return Ok(p);
            }
            if t == kind::TEXT_MESSAGE {
                self.messages.push(String::from_utf8_lossy(&p).to_string());
            }
        }
    }

    /// The newest state: the controller streams at 125 Hz and a client that reads less often
    /// finds a backlog, so this waits for one data package, then takes every package that has
    /// already arrived and returns the last one.
    pub fn state(&mut self) -> anyhow::Result<UrState> {
        let mut newest = None;
        loop {
            while let Some((t, p)) = take_packet(&mut self.pending).map_err(proto)? {
                match t {
                    kind::DATA_PACKAGE if p.first() == Some(&self.output_recipe) => newest = Some(parse_state(&p).map_err(proto)?),
                    kind::TEXT_MESSAGE => self.messages.push(String::from_utf8_lossy(&p).to_string()),
                    _ => {}
                }
            }
            match newest {
                Some(s) if self.receive(false).map_err(proto)? == 0 => return Ok(s),
                Some(_) => {}
                None => {
                    self.receive(true).map_err(proto)?;
                }
            }
        }
    }

    /// Writes the tool speed (m/s, rad/s, base frame) and the move flag.
    pub fn send_speed(&mut self, speed: [f64; 6], moving: bool) -> anyhow::Result<()> {
        let mut p = vec![self.input_recipe];
        for v in speed {
            p.extend(v.to_be_bytes());
        }
        p.extend((moving as i32).to_be_bytes());
        write_packet(&mut self.stream, kind::DATA_PACKAGE, &p).map_err(proto)
    }

    pub fn pause(&mut self) -> anyhow::Result<()> {
        self.request(kind::PAUSE, &[]).map(|_| ())
    }
}

/// The Dashboard server client: one command per line, one answer per line.
pub struct Dashboard {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
    pub greeting: String,
}

impl Dashboard {
    pub fn connect(host: &str, port: u16, timeout: Duration) -> anyhow::Result<Self> {
        let addr = std::net::ToSocketAddrs::to_socket_addrs(&(host, port))?.next().ok_or_else(|| anyhow::anyhow!("{host}: no address"))?;
        let s = TcpStream::connect_timeout(&addr, timeout).map_err(|e| anyhow::anyhow!("Dashboard {host}:{port}: {e}"))?;
        s.set_read_timeout(Some(timeout))?;
        let mut d = Self { reader: BufReader::new(s.try_clone()?), writer: s, greeting: String::new() };
        d.greeting = d.line()?;
        Ok(d)
    }

    fn line(&mut self) -> anyhow::Result<String> {
        let mut l = String::new();
        if self.reader.read_line(&mut l).map_err(|e| anyhow::anyhow!("Dashboard: {e}"))? == 0 {
            anyhow::bail!("Dashboard: the connection closed");
        }
        Ok(l.trim_end().to_string())
    }

    pub fn command(&mut self, cmd: &str) -> anyhow::Result<String> {
        self.writer.write_all(format!("{cmd}\n").as_bytes()).map_err(|e| anyhow::anyhow!("Dashboard: {e}"))?;
        self.line()
    }
}

/// Where the arm may go and how fast (base frame).
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub workspace_min: [f64; 3],
    pub workspace_max: [f64; 3],
    pub max_speed: f64,
    pub max_angular_speed: f64,
    /// The arm may lag the twin by this much before the link stops (m).
    pub max_tracking_error: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self { workspace_min: [-0.8, -0.8, 0.02], workspace_max: [0.8, 0.8, 0.8], max_speed: 0.1, max_angular_speed: 0.5, max_tracking_error: 0.05 }
    }
}

pub struct Ur5eLink {
    pub host: String,
    rtde: Rtde,
    dashboard: Dashboard,
    pub limits: Limits,
    /// The simulated world's origin in the arm's base frame (m).
    pub sim_to_base: [f64; 3],
    /// Control period of the policy's actions (s).
    pub period: f64,
    moving: bool,
    pub sent: usize,
}

impl Ur5eLink {
    /// Connects and refuses unless the arm is in remote control, running, and safe.
    pub fn connect(host: &str, rtde_port: u16, dashboard_port: u16, timeout: Duration) -> anyhow::Result<Self> {
        let mut dashboard = Dashboard::connect(host, dashboard_port, timeout)?;
        let remote = dashboard.command("is in remote control")?;
        if remote.trim() != "true" {
            anyhow::bail!("the UR5e at {host} is not in remote control mode (Dashboard: '{remote}'); switch it on the teach pendant");
        }
        let mode = dashboard.command("robotmode")?;
        if !mode.contains("RUNNING") {
            anyhow::bail!("the UR5e at {host} is not running (Dashboard: '{mode}')");
        }
        let safety = dashboard.command("safetystatus")?;
        if !safety.contains("NORMAL") {
            anyhow::bail!("the UR5e at {host} is not in normal safety (Dashboard: '{safety}')");
        }
        let rtde = Rtde::connect(host, rtde_port, timeout)?;
        Ok(Self { host: host.into(), rtde, dashboard, limits: Limits::default(), sim_to_base: [0.0; 3], period: 0.5, moving: false, sent: 0 })
    }

    pub fn state(&mut self) -> anyhow::Result<UrState> {
        self.rtde.state()
    }

    /// Stops: zero speed and the move flag off over RTDE, `stop` over the Dashboard.
    pub fn stop(&mut self) -> anyhow::Result<String> {
        let a = self.rtde.send_speed([0.0; 6], false);
        let b = self.dashboard.command("stop");
        self.moving = false;
        a?;
        b
    }

    fn to_base(&self, p: [f64; 3]) -> [f64; 3] {
        [p[0] + self.sim_to_base[0], p[1] + self.sim_to_base[1], p[2] + self.sim_to_base[2]]
    }
}

fn clamp_norm(v: [f64; 3], max: f64) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    if n > max {
        v.map(|x| x * max / n)
    } else {
        v
    }
}

impl RobotLink for Ur5eLink {
    fn name(&self) -> String {
        format!("UR5e at {}", self.host)
    }

    fn start_state(&mut self) -> anyhow::Result<StartState> {
        let s = self.rtde.state()?;
        let q = nalgebra::UnitQuaternion::from_scaled_axis(nalgebra::Vector3::new(s.tcp_pose[3], s.tcp_pose[4], s.tcp_pose[5]));
        let base = |i| s.tcp_pose[i] - self.sim_to_base[i];
        Ok(StartState { object_pos: [f64::NAN; 3], object_quat: [f64::NAN; 4], tcp_pos: [base(0), base(1), base(2)], tcp_quat: [q.w, q.i, q.j, q.k] })
    }

    fn execute(&mut self, plan: &PlanRequest, stop: &AtomicBool, on_step: &mut dyn FnMut(usize, f64)) -> anyhow::Result<ExecutionReport> {
        let spec = dexdiff_sim::scenarios::load(&plan.scenario)?;
        let mut twin = dexdiff_sim::Env::new(dexdiff_sim::EnvConfig { spec, robot: dexdiff_sim::RobotSource::Builtin })?;
        twin.reset_with_plan(plan.seed, plan.plan.clone())?;
        let mut actor = Actor::new(plan.controller, &twin, &plan.plan, plan.seed, load_policy(plan)?, plan.target_return, false)?;
        let mut obs = twin.observation();
        let (mut prev, mut responses) = (None, vec![]);
        let horizon = twin.spec().horizon;
        // Where the arm is (base frame): each speed aims from here at the twin's next position,
        // so time spent computing between commands does not add up to drift.
        let mut arm = self.rtde.state()?.tcp_pose;
        for step in 0..horizon {
            if stop.load(Ordering::SeqCst) {
                responses.push(format!("stop: {}", self.stop()?));
                return Ok(ExecutionReport {
                    steps: step,
                    success: None,
                    distance_error: twin.current_errors().2,
                    episode_return: 0.0,
                    stopped: true,
                    responses,
                });
            }
            let (a, _, _) = actor.act(&twin, &obs, prev)?;
            let r = twin.step(&a)?;
            prev = Some(r.reward);
            obs = r.obs;
            if r.episode.is_some() {
                // The twin's last step ran its scripted close-and-lift. This link drives no
                // gripper, so that motion is not sent: the arm stops at the grasp pose.
                responses.push("the twin's close-and-lift was not sent (this link drives no gripper)".into());
                on_step(step + 1, r.distance_error);
                break;
            }
            let after = twin.tcp_pose().pos;
            // From the arm to where the twin went, over one period → a speed, within the limits.
            let target = self.to_base([after.x, after.y, after.z]);
            if (0..3).any(|i| target[i] < self.limits.workspace_min[i] || target[i] > self.limits.workspace_max[i]) {
                responses.push(format!("stop: {}", self.stop()?));
                anyhow::bail!("action {step}: the tool would leave the workspace at {target:?}; stopped");
            }
            let v = clamp_norm(std::array::from_fn(|i| (target[i] - arm[i]) / self.period), self.limits.max_speed);
            let w = clamp_norm([a[3], a[4], a[5]].map(|x| x * twin.spec().controller.max_rotation / self.period), self.limits.max_angular_speed);
            // A lost connection ends the motion here: nothing more is sent.
            let sent_at = std::time::Instant::now();
            if let Err(e) = self.rtde.send_speed([v[0], v[1], v[2], w[0], w[1], w[2]], true) {
                self.moving = false;
                anyhow::bail!("connection to the UR5e lost after {step} actions ({e}); the controller's RTDE watchdog stops the program");
            }
            self.moving = true;
            self.sent += 1;
            // The arm applies this speed for one control period; then its newest state is
            // compared with where the twin went.
            std::thread::sleep(Duration::from_secs_f64(self.period).saturating_sub(sent_at.elapsed()));
            let s = match self.rtde.state() {
                Ok(s) => s,
                Err(e) => {
                    self.moving = false;
                    anyhow::bail!("connection to the UR5e lost after {} actions ({e}); nothing more was sent", step + 1);
                }
            };
            arm = s.tcp_pose;
            let lag = (0..3).map(|i| (arm[i] - target[i]).powi(2)).sum::<f64>().sqrt();
            if lag > self.limits.max_tracking_error {
                responses.push(format!("stop: {}", self.stop()?));
                anyhow::bail!("action {step}: the arm is {lag:.3} m from the planned path; stopped");
            }
            if s.safety_mode != SAFETY_MODE_NORMAL || s.robot_mode != ROBOT_MODE_RUNNING {
                self.moving = false;
                anyhow::bail!("action {step}: the robot left normal operation (robot_mode {}, safety_mode {})", s.robot_mode, s.safety_mode);
            }
            on_step(step + 1, r.distance_error);
        }
        responses.push(format!("motion done: {}", self.stop()?));
        Ok(ExecutionReport { steps: twin.step_count, success: None, distance_error: twin.current_errors().2, episode_return: 0.0, stopped: false, responses })
    }

    fn is_stopped(&self) -> bool {
        !self.moving
    }
}
