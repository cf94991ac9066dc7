use std::collections::HashMap;

use super::*;
use egtqc_core::env::Env;
use egtqc_tasks::mujoco::MjModel;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-12
}

fn scene_of(xml: &str) -> Scene {
    Scene::new(MjModel::from_xml_string(xml).unwrap())
}

#[test]
fn quaternions_turn_from_mujocos_w_first_to_ros_x_first() {
    // 90° about z: MuJoCo writes [cos 45°, 0, 0, sin 45°].
    let h = std::f64::consts::FRAC_1_SQRT_2;
    let pose = egtqc_tasks::mujoco::scene::isometry([1.0, 2.0, 3.0], [h, 0.0, 0.0, h]);
    let t = ros_transform(&pose);
    assert_eq!(t.translation, Vector3::new(1.0, 2.0, 3.0));
    let q = t.rotation;
    assert!(
        close(q.x, 0.0) && close(q.y, 0.0) && close(q.z, h) && close(q.w, h),
        "{q:?}"
    );
    // It turns x into y, and the message converts back to the same pose.
    let x = pose.rotation * nalgebra::Vector3::x();
    assert!(close(x.x, 0.0) && close(x.y, 1.0) && close(x.z, 0.0));
    let back = from_ros_transform(&t);
    assert!((back.to_homogeneous() - pose.to_homogeneous()).abs().max() < 1e-15);
    assert_eq!(ros_pose(&pose).orientation, q);
}

#[test]
fn each_geom_type_becomes_its_marker() {
    let scene = scene_of(
        "<mujoco><asset><mesh name='brick' vertex='0 0 0  1 0 0  0 2 0  1 2 0  0 0 3  1 0 3  0 2 3  1 2 3'/></asset>\
         <worldbody>\
         <geom name='plane' type='plane' size='2 3 0.1'/>\
         <geom name='floor' type='plane' size='0 0 1'/>\
         <body name='b' pos='0 0 1'>\
           <geom name='sphere' type='sphere' size='0.1'/>\
           <geom name='capsule' type='capsule' size='0.05 0.2' pos='1 0 0'/>\
           <geom name='ellipsoid' type='ellipsoid' size='0.1 0.2 0.3'/>\
           <geom name='cylinder' type='cylinder' size='0.1 0.4'/>\
           <geom name='box' type='box' size='0.1 0.2 0.3' rgba='0 1 0 0.5'/>\
           <geom name='mesh' type='mesh' mesh='brick'/>\
           <geom name='hidden' type='box' size='1 1 1' group='3'/>\
           <geom name='clear' type='box' size='1 1 1' rgba='1 1 1 0'/>\
         </body></worldbody></mujoco>",
    );
    let frames = frame_names(scene.bodies());
    let markers = geom_markers(&scene, &frames);
    let kinds: Vec<i32> = markers.iter().map(|m| m.type_).collect();
    let (cube, sphere, cyl) = (Marker::CUBE, Marker::SPHERE, Marker::CYLINDER);
    assert_eq!(
        kinds,
        [cube, cube, sphere, cyl, sphere, sphere, sphere, cyl, cube, cube],
        "plane, infinite plane, sphere, capsule (3), ellipsoid, cylinder, box, mesh; hidden and \
         transparent geoms left out"
    );
    let scale = |i: usize| {
        let s = markers[i].scale;
        [s.x, s.y, s.z]
    };
    assert_eq!(scale(0), [4.0, 6.0, PLANE_THICKNESS]);
    assert_eq!(markers[0].pose.position.z, -PLANE_THICKNESS / 2.0);
    assert_eq!(scale(1), [20.0, 20.0, PLANE_THICKNESS]);
    assert_eq!(scale(2), [0.2, 0.2, 0.2]);
    // The capsule: a cylinder of its length and two spheres at its ends.
    assert_eq!(scale(3), [0.1, 0.1, 0.4]);
    assert_eq!(scale(4), [0.1, 0.1, 0.1]);
    let ends: Vec<f64> = [4, 5].iter().map(|&i| markers[i].pose.position.z).collect();
    assert!(close(ends[0], 0.2) && close(ends[1], -0.2), "{ends:?}");
    assert_eq!(markers[4].pose.position.x, 1.0);
    assert_eq!(scale(6), [0.2, 0.4, 0.6]);
    assert_eq!(scale(7), [0.2, 0.2, 0.8]);
    assert_eq!(scale(8), [0.2, 0.4, 0.6]);
    assert_eq!(
        markers[8].color,
        ColorRGBA {
            r: 0.0,
            g: 1.0,
            b: 0.0,
            a: 0.5
        }
    );
    // The mesh's bounding box: 1 × 2 × 3 whatever frame MuJoCo moved the mesh into.
    let mut mesh = scale(9);
    mesh.sort_by(f64::total_cmp);
    assert!(
        mesh.iter()
            .zip([1.0, 2.0, 3.0])
            .all(|(a, b)| (a - b).abs() < 1e-9),
        "{mesh:?}"
    );
    assert!(markers[..2]
        .iter()
        .all(|m| m.header.frame_id == WORLD_FRAME));
    assert!(markers[2..]
        .iter()
        .all(|m| m.header.frame_id == "b" && m.frame_locked));
    let ids: Vec<i32> = markers.iter().map(|m| m.id).collect();
    assert_eq!(ids, (0..10).collect::<Vec<_>>());
}

#[test]
fn frames_are_named_after_bodies_and_unnamed_ones_get_stable_names() {
    let scene = scene_of(
        "<mujoco><worldbody><body name='body_2'><body/></body><body name='/lead'>\
         <body/></body></worldbody></mujoco>",
    );
    let frames = frame_names(scene.bodies());
    assert_eq!(frames, ["world", "body_2", "body_2_", "lead", "body_4"]);
    // No named body, no geom at all: a tree still, and no markers.
    let bare = scene_of(
        "<mujoco><worldbody><body><joint/><inertial pos='0 0 0' mass='1' diaginertia='1 1 1'/>\
         <body/></body></worldbody></mujoco>",
    );
    let mut feed = SceneFeed::new(bare);
    let out = feed
        .update(
            &SimState {
                qpos: vec![0.5],
                ..SimState::default()
            },
            Time::default(),
        )
        .unwrap();
    let edges: Vec<(&str, &str)> = out
        .tf
        .transforms
        .iter()
        .map(|t| (t.header.frame_id.as_str(), t.child_frame_id.as_str()))
        .collect();
    assert_eq!(edges, [("world", "body_1"), ("body_1", "body_2")]);
    assert!(out.markers.unwrap().markers.is_empty());
}

/// Checks that the tree of `tf` is connected: one parent per child, every frame reaches the
/// world, no cycles. Returns each frame's parent.
fn assert_tree(tf: &TFMessage) -> HashMap<&str, &str> {
    let mut parent = HashMap::new();
    for t in &tf.transforms {
        let old = parent.insert(t.child_frame_id.as_str(), t.header.frame_id.as_str());
        assert!(old.is_none(), "{} has two parents", t.child_frame_id);
    }
    assert!(!parent.contains_key(WORLD_FRAME));
    for &child in parent.keys() {
        let (mut frame, mut hops) = (child, 0);
        while frame != WORLD_FRAME {
            frame = *parent
                .get(frame)
                .unwrap_or_else(|| panic!("{child} does not reach world"));
            hops += 1;
            assert!(hops <= parent.len(), "cycle through {child}");
        }
    }
    parent
}

/// Composes `tf` from the world down and compares every frame with the task's `xpos`/`xquat`.
fn assert_tf_matches(tf: &TFMessage, frames: &[String], xpos: &[[f64; 3]], xquat: &[[f64; 4]]) {
    let parent = assert_tree(tf);
    let local: HashMap<&str, Isometry3<f64>> = tf
        .transforms
        .iter()
        .map(|t| (t.child_frame_id.as_str(), from_ros_transform(&t.transform)))
        .collect();
    fn world_of(
        f: &str,
        p: &HashMap<&str, &str>,
        l: &HashMap<&str, Isometry3<f64>>,
    ) -> Isometry3<f64> {
        match p.get(f) {
            None => Isometry3::identity(),
            Some(up) => world_of(up, p, l) * l[f],
        }
    }
    assert_eq!(frames.len(), xpos.len());
    for (b, frame) in frames.iter().enumerate() {
        let pose = world_of(frame, &parent, &local);
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        let got = [t.x, t.y, t.z, q.w, q.i, q.j, q.k];
        let want = [
            xpos[b][0],
            xpos[b][1],
            xpos[b][2],
            xquat[b][0],
            xquat[b][1],
            xquat[b][2],
            xquat[b][3],
        ];
        assert!(
            got.iter().zip(want).all(|(g, w)| close(*g, w)),
            "{frame}: {got:?} vs {want:?}"
        );
    }
}

#[test]
fn fetch_tf_composes_to_mujocos_poses_and_the_goal_is_drawn() {
    let mut task = egtqc_tasks::fetch::make("fetch:reach").unwrap();
    let mut feed = SceneFeed::for_task("fetch:reach").unwrap().unwrap();
    task.reset(11);
    let first = feed
        .update(&task.snapshot().unwrap(), Time::default())
        .unwrap();
    let markers = first.markers.expect("markers with the first state");
    for k in 0..3 {
        task.step(&[0.4, 0.2 - 0.2 * k as f64, -0.3, 0.0]).unwrap();
    }
    let stamp = Time { sec: 1, nanosec: 5 };
    let out = feed.update(&task.snapshot().unwrap(), stamp).unwrap();
    assert_eq!(out.markers, None, "same goal: nothing to resend");
    assert!(out.tf.transforms.iter().all(|t| t.header.stamp == stamp));
    let d = task.data();
    assert_tf_matches(&out.tf, feed.frames(), d.xpos(), d.xquat());
    assert!(feed.frames().iter().any(|f| f == "robot0:gripper_link"));

    let goal = markers.markers.last().unwrap();
    assert_eq!((goal.ns.as_str(), goal.type_), (GOAL_NS, Marker::SPHERE));
    let p = goal.pose.position;
    assert_eq!(
        [p.x, p.y, p.z],
        <[f64; 3]>::try_from(task.desired_goal()).unwrap()
    );
    // A new episode moves the goal: the markers go out again, the geoms unchanged.
    task.reset(12);
    let again = feed
        .update(&task.snapshot().unwrap(), stamp)
        .unwrap()
        .markers
        .unwrap();
    let moved = again.markers.last().unwrap().pose.position;
    assert_eq!(
        [moved.x, moved.y, moved.z],
        <[f64; 3]>::try_from(task.desired_goal()).unwrap()
    );
    assert_ne!(moved, p);
    let n = markers.markers.len();
    assert_eq!(again.markers.len(), n);
    for (a, b) in again.markers[..n - 1].iter().zip(&markers.markers[..n - 1]) {
        assert_eq!(
            (&a.ns, a.id, a.pose, a.scale),
            (&b.ns, b.id, b.pose, b.scale)
        );
    }
    assert!(n > 20, "the robot's links, table and floor: {n}");
}

#[test]
fn walker_tf_composes_to_mujocos_poses() {
    let mut task = egtqc_tasks::dmc::DmcTask::new("dmc:walker-walk").unwrap();
    let mut feed = SceneFeed::for_task("dmc:walker-walk").unwrap().unwrap();
    task.reset(2);
    for _ in 0..5 {
        task.step(&[0.5, -0.5, 0.2, 0.3, -0.1, 0.4]).unwrap();
    }
    let out = feed
        .update(&task.snapshot().unwrap(), Time::default())
        .unwrap();
    let d = task.physics().data();
    assert_tf_matches(&out.tf, feed.frames(), d.xpos(), d.xquat());
    let markers = out.markers.unwrap().markers;
    assert!(
        markers.iter().all(|m| m.ns == GEOMS_NS),
        "no goal for walker"
    );
    assert!(
        markers.iter().any(|m| m.type_ == Marker::CYLINDER),
        "capsule limbs"
    );
    assert!(SceneFeed::for_task("pendulum").unwrap().is_none());
}

/// In standard mode the sites Fetch observes are frames too: children of their bodies, named
/// after the site (the object's suffixed: its body has the name), composing to MuJoCo's
/// `site_xpos`; the goal's site is left out, and without `with_site_frames` nothing changes.
#[test]
fn fetch_sites_are_frames_in_standard_mode_only() {
    let mut task = egtqc_tasks::fetch::make("fetch:push").unwrap();
    let plain = SceneFeed::for_task("fetch:push").unwrap().unwrap();
    let mut feed = SceneFeed::for_task("fetch:push")
        .unwrap()
        .unwrap()
        .with_site_frames();
    assert!(plain.site_frames().is_empty());
    let names: Vec<&str> = feed.site_frames().iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["robot0:grip", "object0_site"]);
    task.reset(6);
    for k in 0..4 {
        task.step(&[0.3, -0.4, 0.1 * k as f64, 0.0]).unwrap();
    }
    let out = feed
        .update(&task.snapshot().unwrap(), Time::default())
        .unwrap();
    let parent = assert_tree(&out.tf);
    assert_eq!(parent["robot0:grip"], "robot0:gripper_link");
    assert_eq!(parent["object0_site"], "object0");
    let bodies = feed.frames().len() - 1;
    assert_eq!(out.tf.transforms.len(), bodies + 2);
    let local: HashMap<&str, Isometry3<f64>> = out
        .tf
        .transforms
        .iter()
        .map(|t| (t.child_frame_id.as_str(), from_ros_transform(&t.transform)))
        .collect();
    // Push's observation starts with the two sites' `site_xpos`: grip, then object.
    let obs = task.observation().to_vec();
    for (frame, at) in [("robot0:grip", 0), ("object0_site", 3)] {
        let mut pose = Isometry3::identity();
        let mut f = frame;
        while f != WORLD_FRAME {
            pose = local[f] * pose;
            f = parent[f];
        }
        let t = pose.translation.vector;
        for i in 0..3 {
            assert!(close(t[i], obs[at + i]), "{frame}: {t:?} vs {obs:?}");
        }
    }
}
