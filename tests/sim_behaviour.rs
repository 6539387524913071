//! Behaviour of the quasi-static world through the public API: contact, grasp, release, push,
//! drawers, knobs, predicates and determinism.

use regen::glam::{Quat, Vec3};
use regen::render::Camera;
use regen::sim::{Action, Body, BodyKind, Part, Pose, Shape, World, WorldSpec, kinematics};
use regen::suites::assets;
use regen::suites::{Perturbation, Place, Predicate, Split, Suite, TaskId, run_expert, run_expert_perturbed};

const TABLE_Z: f32 = 0.9;

fn camera() -> Camera {
    Camera {
        eye: Vec3::new(1.0, 0.0, 1.5),
        target: Vec3::new(0.0, 0.0, 0.9),
        up: Vec3::Z,
        fov_y_deg: 50.0,
        near: 0.05,
        far: 4.0,
    }
}

/// A table and one free box (4 x 4 x 6 cm) 0.40 m in front of the robot.
fn box_world(box_xy: (f32, f32)) -> World {
    let table = assets::slab("table", (0.0, 0.0), (1.2, 1.2, 0.05), TABLE_Z, [0.7, 0.6, 0.4]);
    let cube = Body::new(
        "cube",
        vec![Part::new(Shape::cuboid(0.04, 0.04, 0.06), Pose::IDENTITY, [0.9, 0.1, 0.1])],
        Pose::from_pos(Vec3::new(box_xy.0, box_xy.1, TABLE_Z + 0.1)),
        BodyKind::Free,
    );
    let spec = WorldSpec {
        bodies: vec![table, cube],
        robot_base: Pose::from_pos(Vec3::new(-0.4, 0.0, TABLE_Z)),
        control_hz: 20.0,
        agentview: camera(),
    };
    let mut w = World::new(spec, kinematics::READY_JOINTS, regen::sim::hand::GRIPPER_OPEN);
    w.settle_all();
    w
}

/// Drives the TCP toward `target` (world) for up to `n` steps with the gripper command `grip`.
fn drive(w: &mut World, target: Vec3, grip: f32, n: usize) {
    for _ in 0..n {
        let tcp = w.tcp_pose();
        let d = (target - tcp.pos) / regen::sim::POS_SCALE;
        let d = if d.length() > 0.5 { d * (0.5 / d.length()) } else { d };
        let down = Quat::from_rotation_x(std::f32::consts::PI);
        let r = (down * tcp.rot.conjugate()).normalize();
        let r = if r.w < 0.0 { -r } else { r };
        let r = r.to_scaled_axis() / regen::sim::ROT_SCALE;
        w.step(&Action([d.x, d.y, d.z, r.x, r.y, r.z, grip]));
    }
}

fn cube_pos(w: &World) -> Vec3 {
    w.body("cube").unwrap().pose.pos
}

#[test]
fn objects_settle_onto_the_table() {
    let w = box_world((0.0, 0.0));
    let z = cube_pos(&w).z;
    assert!((z - (TABLE_Z + 0.03)).abs() < 1e-3, "cube centre at {z}");
    let cube = w.body_index("cube").unwrap();
    let table = w.body_index("table").unwrap();
    assert!(w.in_contact(cube, table));
}

#[test]
fn grasp_lift_carry_release_and_fall() {
    let mut w = box_world((0.0, 0.0));
    let c = cube_pos(&w);
    drive(&mut w, c + Vec3::new(0.0, 0.0, 0.12), -1.0, 40);
    drive(&mut w, c + Vec3::new(0.0, 0.0, 0.0), -1.0, 40);
    drive(&mut w, c, 1.0, 10);
    assert_eq!(w.grasped(), Some("cube"), "closing fingers around the cube grasp it");
    let width = w.gripper_gap();
    assert!((width - 0.04).abs() < 2e-3, "fingers stop on the cube (gap {width})");
    // Lift and carry: the cube follows the hand rigidly.
    drive(&mut w, c + Vec3::new(0.1, 0.05, 0.15), 1.0, 40);
    let held = cube_pos(&w);
    assert!(held.z > TABLE_Z + 0.15, "lifted to {held}");
    let offset = w.tcp_pose().pos - held;
    drive(&mut w, c + Vec3::new(0.1, 0.1, 0.15), 1.0, 10);
    assert!(((w.tcp_pose().pos - cube_pos(&w)) - offset).length() < 1e-4, "rigid while held");
    // Release: it falls and settles on the table at its new place.
    let here = w.tcp_pose().pos;
    drive(&mut w, here, -1.0, 20);
    assert_eq!(w.grasped(), None);
    let p = cube_pos(&w);
    assert!((p.z - (TABLE_Z + 0.03)).abs() < 2e-3, "fell to the table: {p}");
    assert!((p.x - (c.x + 0.1)).abs() < 0.01 && (p.y - (c.y + 0.1)).abs() < 0.01);
}

#[test]
fn closing_on_nothing_grasps_nothing() {
    let mut w = box_world((0.2, 0.2));
    drive(&mut w, Vec3::new(0.0, 0.0, TABLE_Z + 0.1), 1.0, 15);
    assert_eq!(w.grasped(), None);
    assert!(w.gripper_units() < 1.0);
}

#[test]
fn the_hand_never_passes_through_the_table() {
    let mut w = box_world((0.3, 0.3));
    drive(&mut w, Vec3::new(0.0, 0.0, TABLE_Z - 0.2), -1.0, 60);
    let fingertip = w.tcp_pose().pos.z - 0.015;
    assert!(fingertip > TABLE_Z - 1.5e-3, "fingertips at {fingertip}");
}

#[test]
fn a_hand_pressed_on_the_table_slides_along_it() {
    let mut w = box_world((0.3, 0.3));
    // Down onto the table, then keep pressing down while moving forward.
    drive(&mut w, Vec3::new(-0.1, -0.1, TABLE_Z - 0.2), -1.0, 60);
    let start = w.tcp_pose().pos;
    let mut blocked = 0;
    for _ in 0..10 {
        let info = w.step(&Action([0.4, 0.0, -0.4, 0.0, 0.0, 0.0, -1.0]));
        blocked += usize::from(info.motion_fraction < 1.0);
    }
    let end = w.tcp_pose().pos;
    assert!(blocked >= 8, "only {blocked} of 10 steps pressed into the table");
    // 10 steps x 0.4 x 5 cm = 0.2 m commanded forward; it slides most of it (the hand of the
    // world before the slide froze at the first contact).
    assert!(end.x > start.x + 0.12, "slid from {start} to {end}");
    assert!((end.y - start.y).abs() < 0.01, "kept its line: {start} -> {end}");
    let fingertip = end.z - 0.015;
    assert!(fingertip > TABLE_Z - 1.5e-3, "fingertips at {fingertip}");
}

#[test]
fn the_hand_pushes_objects_it_runs_into() {
    let mut w = box_world((0.05, 0.0));
    let start = cube_pos(&w);
    // Lower the hand beside the cube, then sweep through it along +x.
    drive(&mut w, Vec3::new(-0.1, 0.0, TABLE_Z + 0.1), 1.0, 40);
    drive(&mut w, Vec3::new(-0.1, 0.0, TABLE_Z + 0.03), 1.0, 40);
    drive(&mut w, Vec3::new(0.05, 0.0, TABLE_Z + 0.03), 1.0, 60);
    let end = cube_pos(&w);
    assert!(end.x > start.x + 0.05, "pushed from {start} to {end}");
    assert!((end.z - start.z).abs() < 1e-3, "stays on the table");
    assert_eq!(w.grasped(), None);
}

#[test]
fn drawers_slide_and_knobs_turn_by_expert() {
    let suite = Suite::Goal;
    for (task, body) in [(0, "wooden_cabinet_1_middle"), (7, "flat_stove_1_knob")] {
        let t = suite.task(TaskId(task)).unwrap();
        let init = suite.init_state(TaskId(task), Split::Train, 0).unwrap();
        let before = t.build_world(init).body(body).unwrap().joint_value().unwrap();
        let run = run_expert(&t, init, suite.step_budget(), 1.0, 0);
        assert!(run.success, "task {task} succeeds");
        let mut w = t.build_world(init);
        for a in &run.actions {
            w.step(&Action(*a));
        }
        let after = w.body(body).unwrap().joint_value().unwrap();
        if task == 0 {
            assert!(after < -0.14 && before > -0.01, "drawer {before} -> {after}");
        } else {
            assert!(after >= 0.5 && before.abs() < 0.01, "knob {before} -> {after}");
        }
    }
}

#[test]
fn predicates_follow_libero_thresholds() {
    let suite = Suite::Goal;
    let t = suite.task(TaskId(8)).unwrap();
    let mut w = t.build_world(suite.init_state(TaskId(8), Split::Train, 0).unwrap());
    let on = Predicate::On("akita_black_bowl_1".into(), Place::Object("plate_1".into()));
    assert!(!on.holds(&w));
    // Put the bowl on the plate through the state API: within 3 cm and touching, it holds.
    let plate = w.body("plate_1").unwrap().pose.pos;
    let mut s = w.state();
    for (name, pose) in &mut s.objects {
        if name == "akita_black_bowl_1" {
            pose.pos = plate + Vec3::new(0.02, 0.0, 0.1);
        }
    }
    w.set_state(&s);
    w.settle_all();
    assert!(on.holds(&w), "bowl settled on the plate 2 cm off-centre");
    let mut s = w.state();
    for (name, pose) in &mut s.objects {
        if name == "akita_black_bowl_1" {
            pose.pos.x += 0.015;
        }
    }
    w.set_state(&s);
    assert!(!on.holds(&w), "3.5 cm off-centre is not On");
    // Open: drawer slide below -0.14 m.
    let open = Predicate::Open("wooden_cabinet_1_middle".into());
    let mut s = w.state();
    for (name, q) in &mut s.articulations {
        if name == "wooden_cabinet_1_middle" {
            *q = -0.139;
        }
    }
    w.set_state(&s);
    assert!(!open.holds(&w));
    for (name, q) in &mut s.articulations {
        if name == "wooden_cabinet_1_middle" {
            *q = -0.141;
        }
    }
    w.set_state(&s);
    assert!(open.holds(&w));
    let on_stove = Predicate::TurnOn("flat_stove_1_knob".into());
    assert!(!on_stove.holds(&w));
}

#[test]
fn same_seed_same_episode_different_seed_different_episode() {
    let suite = Suite::Goal;
    let t = suite.task(TaskId(6)).unwrap();
    let init = suite.init_state(TaskId(6), Split::Train, 3).unwrap();
    let a = run_expert(&t, init, 300, 1.0, 42);
    let b = run_expert(&t, init, 300, 1.0, 42);
    assert_eq!(a.actions, b.actions);
    assert_eq!(a.states, b.states);
    let c = run_expert(&t, init, 300, 1.0, 43);
    assert_ne!(a.actions, c.actions);
    // Init states are fixed per index and differ between indices and splits.
    let w0 = t.build_world(init).state();
    assert_eq!(w0, t.build_world(init).state());
    let other = suite.init_state(TaskId(6), Split::Train, 4).unwrap();
    assert_ne!(w0.objects, t.build_world(other).state().objects);
    let test = suite.init_state(TaskId(6), Split::Test, 3).unwrap();
    assert_ne!(init.seed, test.seed);
}

#[test]
fn state_round_trip_reproduces_the_world() {
    let suite = Suite::Goal;
    let t = suite.task(TaskId(1)).unwrap();
    let init = suite.init_state(TaskId(1), Split::Train, 0).unwrap();
    let run = run_expert(&t, init, 300, 1.0, 0);
    let mid = run.states.len() / 2;
    let mut w = t.build_world(init);
    w.set_state(&run.states[mid]);
    for a in &run.actions[mid..] {
        w.step(&Action(*a));
    }
    assert!(t.success(&w), "re-executing the second half from the saved state succeeds");
}

#[test]
fn bad_suites_tasks_and_inits_are_errors() {
    assert!("kitchenette".parse::<Suite>().is_err());
    assert!(Suite::Goal.task(TaskId(10)).is_err());
    assert!(Suite::Kitchen.task(TaskId(3)).is_err());
    assert!(Suite::Goal.init_state(TaskId(0), Split::Train, 50).is_err());
    assert!(Suite::Goal.init_state(TaskId(0), Split::Test, 5000).is_ok());
}

#[test]
fn dart_perturbation_moves_the_state_but_records_the_experts_commands() {
    let suite = Suite::Spatial;
    let t = suite.task(TaskId(2)).unwrap();
    let init = suite.init_state(TaskId(2), Split::Train, 0).unwrap();
    let plain = run_expert(&t, init, 300, 1.0, 5);
    assert_eq!(run_expert_perturbed(&t, init, 300, 1.0, 5, Perturbation::NONE).actions, plain.actions);
    let p = Perturbation { scale: 0.1, hold: 4 };
    let a = run_expert_perturbed(&t, init, 300, 1.0, 5, p);
    assert_eq!(a.actions, run_expert_perturbed(&t, init, 300, 1.0, 5, p).actions, "seeded");
    assert!(a.success, "the expert recovers from small perturbations");
    assert_ne!(a.states, plain.states, "the executed actions were perturbed");
    // Every recorded action is the expert's command for the recorded state: replaying the recorded
    // actions without the perturbation therefore does NOT reproduce the perturbed states.
    let (mut w, mut probe) = (t.build_world(init), t.build_world(init));
    let mut drift = 0f32;
    for (s, act) in a.states.iter().zip(&a.actions) {
        probe.set_state(s);
        drift = drift.max((w.tcp_pose().pos - probe.tcp_pose().pos).length());
        w.step(&Action(*act));
    }
    assert!(drift > 0.005, "perturbed states drift from the recorded commands' path ({drift} m)");
    // The gripper command is never perturbed: it stays a clean +-1.
    assert!(a.actions.iter().all(|x| x[6].abs() == 1.0));
}

#[test]
fn an_expert_taking_over_a_held_drawer_pulls_it_instead_of_letting_go() {
    let suite = Suite::Goal;
    let t = suite.task(TaskId(3)).unwrap();
    let init = suite.init_state(TaskId(3), Split::Train, 0).unwrap();
    let run = run_expert(&t, init, suite.step_budget(), 1.0, 0);
    let first = run.states.iter().position(|s| s.grasped.is_some()).expect("the expert grasps the handle");
    // Two steps into the pull, as a policy's rollout might be when the expert takes over.
    let start = &run.states[first + 2];
    let drawer = |s: &regen::sim::SimState| {
        s.articulations.iter().find(|(n, _)| n == "wooden_cabinet_1_top").map(|(_, q)| *q).unwrap()
    };
    assert!(drawer(start) > -0.05, "barely open when taken over");
    let from = regen::suites::run_expert_from(&t, init, start, suite.step_budget(), 1.0, 0);
    assert!(from.success, "the take-over finishes the task");
    let released = from.states.iter().position(|s| s.grasped.is_none()).expect("it lets go at some point");
    let at_release = drawer(&from.states[released]);
    assert!(at_release < -0.14, "held until the drawer is open, released at {at_release}");
    assert!(from.actions[0][6] > 0.0, "the gripper stays closed");
}

/// Goal's bowl sits straight ahead of the robot, where its rim grasp has a wrist yaw of +90 or -90
/// degrees (a parallel gripper's yaw is defined modulo 180). Whatever the init state and noise
/// seed, the expert must pick the same one: it used to pick either, and a policy trained on both
/// turns averages them into a tilted hand (goal task 3's failure, `docs/wam-recipe.md` section 9).
#[test]
fn the_bowl_straight_ahead_is_grasped_with_one_wrist_yaw() {
    let suite = Suite::Goal;
    let t = suite.task(TaskId(1)).unwrap();
    let mut near_plus_90 = 0;
    for i in 0..12 {
        let init = suite.init_state(TaskId(1), Split::Train, i).unwrap();
        let run = run_expert(&t, init, suite.step_budget(), 1.0, i as u64);
        assert!(run.success, "init {i}");
        let grasp = run.states.iter().find(|s| s.grasped.as_ref().is_some_and(|(n, _)| n.contains("bowl")));
        let mut w = t.build_world(init);
        w.set_state(grasp.expect("the expert grasps the bowl"));
        let p = w.proprio();
        let x = Quat::from_xyzw(p[3], p[4], p[5], p[6]) * Vec3::X;
        let yaw = x.y.atan2(x.x).to_degrees();
        assert!(!(-100.0..-80.0).contains(&yaw), "init {i}: the mirror grasp at yaw {yaw:.0}");
        near_plus_90 += usize::from((80.0..100.0).contains(&yaw));
    }
    assert!(near_plus_90 >= 6, "only {near_plus_90} of 12 grasps at +90");
}
