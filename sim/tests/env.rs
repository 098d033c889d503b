//! The environment's contract: determinism, success, the goal grasp pose, rendering, and
//! loading an external Panda.

use dexdiff_core::{Direction, PlanTuple, Pose, Structure};
use dexdiff_sim::expert::{rollout, NoiseConfig};
use dexdiff_sim::render::{project, Renderer, View};
use dexdiff_sim::world::GRIPPER_OPEN;
use dexdiff_sim::{scenarios, Env, EnvConfig, RobotSource};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

fn env(scene: &str) -> Env {
    Env::new(EnvConfig { spec: scenarios::load(scene).unwrap(), robot: RobotSource::Builtin }).unwrap()
}

fn random_episode(env: &mut Env, seed: u64, steps: usize) -> Vec<Vec<f64>> {
    let mut out = vec![env.reset(seed).unwrap()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(99);
    for _ in 0..steps {
        let a: [f64; 6] = std::array::from_fn(|_| rng.gen_range(-1.0..1.0));
        let r = env.step(&a).unwrap();
        out.push(r.obs);
        out.last_mut().unwrap().push(r.reward);
    }
    out
}

#[test]
fn the_same_seed_gives_the_same_episode_bit_for_bit() {
    let mut a = env("basic");
    let mut b = env("basic");
    let ea = random_episode(&mut a, 11, 12);
    // Another episode in between must not leak into the next one.
    random_episode(&mut b, 3, 5);
    let eb = random_episode(&mut b, 11, 12);
    assert_eq!(ea.len(), eb.len());
    for (x, y) in ea.iter().zip(&eb) {
        let bx: Vec<u64> = x.iter().map(|v| v.to_bits()).collect();
        let by: Vec<u64> = y.iter().map(|v| v.to_bits()).collect();
        assert_eq!(bx, by);
    }
    let other = b.reset(12).unwrap();
    assert_ne!(other, ea[0], "a different seed must give a different start");
}

#[test]
fn a_grasped_and_lifted_object_succeeds_and_one_left_flat_does_not() {
    let mut e = env("basic");
    let plan = dexdiff_sim::env::default_plan(e.spec());
    let r = rollout(&mut e, &plan, NoiseConfig::NONE, 5).unwrap();
    assert!(r.info.success, "expert episode should succeed: {:?}", r.info);
    assert!(r.info.lift_height >= 0.10 && r.info.both_fingers);
    assert!(r.info.distance_error < 0.3, "ended near the goal grasp pose: {:?}", r.info);
    assert!(r.info.episode_return > 0.0, "success dominates the return");

    // The arm holding still: the routine closes on air and the book stays flat.
    e.reset(5).unwrap();
    let mut last = None;
    for _ in 0..e.spec().horizon {
        last = e.step(&[0.0; 6]).unwrap().episode;
    }
    let info = last.expect("the horizon ends the episode");
    assert!(!info.success);
    assert!(info.lift_height.abs() < 0.01, "object stayed on the table: {info:?}");
    assert!(info.distance_error > 1.0);
    assert!(e.step(&[0.0; 6]).is_err(), "stepping after the end is refused");
}

#[test]
fn the_goal_grasp_pose_follows_a_rotated_and_tilted_object() {
    let mut e = env("basic");
    e.reset_with_plan(0, PlanTuple::new(Direction::Right, "book", Structure::Edge)).unwrap();
    let local = e.grasp.unwrap().pose_in_object;
    // The right side in basic's front camera is world +y: the book's +y face, 3 cm inside.
    assert!((local.pos - Vector3::new(0.0, 0.075 - 0.03, 0.0)).norm() < 0.02, "{:?}", local.pos);
    let start = e.object_pose();
    for (yaw, tilt) in [(0.5f64, 0.0f64), (0.3, 0.7), (-1.0, 1.4)] {
        let pose = Pose::new(
            start.pos + Vector3::new(0.02, -0.01, 0.05),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw) * UnitQuaternion::from_euler_angles(tilt, 0.0, 0.0),
        );
        e.set_object_pose(&pose);
        let goal = e.goal_pose_world();
        let expect_pos = pose.transform_point(&local.pos);
        assert!((goal.pos - expect_pos).norm() < 1e-9);
        // The approach axis points into the object along its own plane, opening across its thickness.
        let approach = goal.axis(2);
        let opening = goal.axis(1);
        assert!((approach - pose.rot * (-Vector3::y())).norm() < 1e-9);
        assert!((opening - pose.axis(2)).norm() < 1e-9);
        // The goal stays at mid-thickness of the tilted object.
        assert!((goal.pos - pose.pos).dot(&pose.axis(2)).abs() < 1e-9);
    }
}

#[test]
fn the_object_appears_where_the_camera_model_puts_it() {
    let mut e = env("basic");
    e.reset(2).unwrap();
    let cam = e.world.idx.camera("front").unwrap();
    let (w, h) = (256, 192);
    let mut r = Renderer::new(e.world.model(), w, h).unwrap();
    r.set_view(e.world.model(), View::Fixed(cam));
    let img = r.render(&mut e.world.data).unwrap();
    let cpos = Vector3::from(e.world.data.cam_xpos()[cam]);
    let cmat = Matrix3::from_row_slice(&e.world.data.cam_xmat()[cam]);
    let fovy = e.spec().camera("front").unwrap().fovy;
    let obj = e.object_pose();
    let half = e.object_params().half_extents();
    let top = obj.pos + Vector3::new(0.0, 0.0, half.z);
    let (u, v) = project(&cpos, &cmat, fovy, w, h, &top).expect("object in front of the camera");
    assert!(u > 0.0 && u < w as f64 && v > 0.0 && v < h as f64);
    let is_book = |p: [u8; 3]| p[0] > 120 && (p[1] as u32) < 90 && (p[2] as u32) < 90;
    assert!(is_book(img.pixel(u as usize, v as usize)), "pixel at ({u:.0}, {v:.0}) is {:?}", img.pixel(u as usize, v as usize));
    // And the book's colour is found nowhere far from where the model puts it.
    let corners: Vec<(f64, f64)> = [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)]
        .iter()
        .map(|(sx, sy)| project(&cpos, &cmat, fovy, w, h, &obj.transform_point(&Vector3::new(sx * half.x, sy * half.y, half.z))).unwrap())
        .collect();
    let (umin, umax) = corners.iter().fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c.0), a.1.max(c.0)));
    let (vmin, vmax) = corners.iter().fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c.1), a.1.max(c.1)));
    let mut inside = 0;
    for y in 0..h {
        for x in 0..w {
            if is_book(img.pixel(x, y)) {
                let (fx, fy) = (x as f64, y as f64);
                assert!(fx > umin - 6.0 && fx < umax + 6.0 && fy > vmin - 6.0 && fy < vmax + 14.0, "book pixel at ({x}, {y}) outside its projection");
                inside += 1;
            }
        }
    }
    assert!(inside > 100, "the book covers a visible area ({inside} px)");
}

fn menagerie_panda() -> std::path::PathBuf {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/menagerie/franka_emika_panda/panda.xml");
    assert!(p.is_file(), "the Menagerie Panda is expected beside the checkout at {}", p.display());
    p
}

#[test]
fn an_external_menagerie_panda_loads_as_torque_motors_and_tracks() {
    let spec = scenarios::load("basic").unwrap();
    let mut e = Env::new(EnvConfig { spec, robot: RobotSource::External(menagerie_panda()) }).unwrap();
    let m = e.world.model();
    for (i, &a) in e.world.idx.arm_act.iter().enumerate() {
        assert_eq!(m.actuator_gainprm()[a][0], 1.0, "actuator {i} gain");
        assert_eq!(m.actuator_biastype()[a], mujoco_rs::mujoco_c::mjtBias::mjBIAS_NONE);
        let lim = if i < 4 { 87.0 } else { 12.0 };
        assert_eq!(m.actuator_ctrlrange()[a], [-lim, lim]);
    }
    e.reset(0).unwrap();
    let start = e.tcp_pose();
    let goal = start.pos + Vector3::new(0.0, 0.05, 0.0);
    for _ in 0..4 {
        e.drive_to(goal, *start.rot.to_rotation_matrix().matrix(), GRIPPER_OPEN);
    }
    let err = (e.tcp_pose().pos - goal).norm();
    assert!(err < 1e-3, "Menagerie Panda tracking error {err}");
}

#[test]
fn a_bad_spec_file_is_refused_with_its_name_key_and_line() {
    let dir = std::env::temp_dir().join(format!("dexdiff-spec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let src = scenarios::BUILTIN[0].1.replace("horizon = 70", "horizon = \"long\"");
    let path = dir.join("bad.toml");
    std::fs::write(&path, &src).unwrap();
    let e = scenarios::load(path.to_str().unwrap()).unwrap_err();
    let line = src.lines().position(|l| l.starts_with("horizon")).unwrap() + 1;
    assert_eq!(e.key, "horizon");
    assert_eq!(e.line, Some(line));
    assert!(e.to_string().contains("bad.toml"), "{e}");
    let e = scenarios::load("no-such-scene").unwrap_err();
    assert!(e.message.contains("built-in: basic, empty, broad, surround"), "{e}");
}

#[test]
fn the_orbit_camera_model_matches_what_the_renderer_draws() {
    // The studio draws overlays (goal pose, object frame, gripper path) with this model, for
    // the fixed cameras and for the free camera the user orbits with the mouse.
    let mut e = env("basic");
    e.reset(3).unwrap();
    let (w, h) = (240, 180);
    let mut r = Renderer::new(e.world.model(), w, h).unwrap();
    let obj = e.object_pose();
    let half = e.object_params().half_extents();
    let top = obj.pos + Vector3::new(0.0, 0.0, half.z);
    let is_book = |p: [u8; 3]| p[0] > 120 && (p[1] as u32) < 90 && (p[2] as u32) < 90;
    for (azimuth, elevation) in [(180.0, -35.0), (120.0, -60.0), (-150.0, -20.0)] {
        let view = View::Orbit { lookat: [obj.pos.x, obj.pos.y, obj.pos.z], azimuth, elevation, distance: 1.2 };
        r.set_view(e.world.model(), view);
        let img = r.render(&mut e.world.data).unwrap();
        let cam = dexdiff_sim::render::camera_of_view(e.world.model(), &e.world.data, view);
        // The look-at point projects to the image centre, and the book's top is book-coloured.
        let (cu, cv) = cam.project(w, h, &obj.pos).unwrap();
        assert!((cu - w as f64 / 2.0).abs() < 0.5 && (cv - h as f64 / 2.0).abs() < 0.5, "({cu}, {cv})");
        let (u, v) = cam.project(w, h, &top).unwrap();
        assert!(
            is_book(img.pixel(u as usize, v as usize)),
            "az {azimuth} el {elevation}: pixel at ({u:.0}, {v:.0}) is {:?}",
            img.pixel(u as usize, v as usize)
        );
        // A point 40 cm beside the book along the image's right axis lands well to the right.
        let (u2, _) = cam.project(w, h, &(obj.pos + cam.mat.column(0) * 0.4)).unwrap();
        assert!(u2 > u + 20.0, "{u2} vs {u}");
    }
    // The fixed camera's model agrees with the spec's camera.
    let id = e.world.idx.camera("front").unwrap();
    let cam = dexdiff_sim::render::camera_of_view(e.world.model(), &e.world.data, View::Fixed(id));
    let spec_cam = e.spec().camera("front").unwrap();
    assert_eq!(cam.fovy_deg, spec_cam.fovy);
    // And the camera built from the spec alone (what the planner has) is the same camera.
    let from_spec = dexdiff_core::camera::Pinhole::look_at(spec_cam.pos, spec_cam.target, spec_cam.fovy);
    assert!((from_spec.pos - cam.pos).norm() < 1e-9 && (from_spec.mat - cam.mat).norm() < 1e-6, "{from_spec:?} vs {cam:?}");
}
