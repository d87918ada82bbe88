use super::*;
use crate::motion::camera_data::{DepthMap, Intrinsics, Pose};

fn map_with(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> DepthMap {
    let mut m = DepthMap::new(w, h);
    for v in 0..h {
        for u in 0..w {
            m.data[v * w + u] = f(u, v);
        }
    }
    m
}

#[test]
fn robust_depth_ignores_spikes_and_flying_pixels_and_keeps_the_nearest_surface() {
    let f = DepthFilter::default();
    // a spike at the centre of a flat surface
    let m = map_with(9, 9, |u, v| if (u, v) == (4, 4) { 5.0 } else { 2.0 });
    assert_eq!(robust_depth(&m, [4.0, 4.0], &f), Some(2.0));
    // an animal edge: foreground 1.0 left of column 4, background 2.0 right of it, flying
    // pixels (1.5) on column 4 itself
    let edge = map_with(9, 9, |u, _| match u {
        0..=3 => 1.0,
        4 => 1.5,
        _ => 2.0,
    });
    assert_eq!(robust_depth(&edge, [4.0, 4.0], &f), Some(1.0), "a flying pixel takes the nearest supported surface");
    assert_eq!(robust_depth(&edge, [6.0, 4.0], &f), Some(2.0), "a point on the background keeps the background");
    // 1 % noise stays within one surface and the median sits at the truth
    let noisy = map_with(9, 9, |u, v| 3.0 * (1.0 + 0.01 * (((u * 7 + v * 13) % 5) as f32 - 2.0)));
    assert!((robust_depth(&noisy, [4.0, 4.0], &f).unwrap() - 3.0).abs() < 0.031);
    // no depth anywhere, or off the image
    assert_eq!(robust_depth(&DepthMap::new(9, 9), [4.0, 4.0], &f), None);
    assert_eq!(robust_depth(&m, [-20.0, 4.0], &f), None);
    assert_eq!(robust_depth(&m, [f32::NAN, 4.0], &f), None);
}

#[test]
fn pinhole_projection_and_lifting_round_trip_through_a_rotated_camera() {
    let intr = Intrinsics { fx: 500.0, fy: 510.0, cx: 160.0, cy: 120.0, width: 320, height: 240 };
    // a camera 1.2 m up looking down at (2.0, 0.4, 0.1), rolled a little about its axis
    use rapier3d::glamx::{Mat3, Quat, Vec3};
    let (eye, at) = (Vec3::new(0.3, -0.2, 1.2), Vec3::new(2.0, 0.4, 0.1));
    let z = (at - eye).normalize();
    let x = z.cross(Vec3::Z).normalize();
    let q = Quat::from_mat3(&Mat3::from_cols(x, z.cross(x), z)) * Quat::from_rotation_z(0.2);
    let pose = Pose { translation: eye.to_array(), rotation: crate::motion::clip::normalize_quat(q.to_array()).unwrap() };
    let world = [[1.8, 0.4, 0.05], [2.2, 0.9, 0.3], [1.5, 0.0, 0.0]];
    let mut tracks = KeypointTracks::new(vec!["a".into(), "b".into(), "c".into()], 1);
    let mut depth = DepthMap::new(320, 240);
    for (n, p) in world.iter().enumerate() {
        let c = world_to_camera(&pose, *p);
        let px = intr.project(c).expect("in front of the camera");
        assert!(px[0] > 3.0 && px[0] < 316.0 && px[1] > 3.0 && px[1] < 236.0, "{px:?}");
        tracks.set(0, n, px, 1.0);
        let (u, v) = ((px[0] + 0.5).floor() as usize, (px[1] + 0.5).floor() as usize);
        for dv in 0..5 {
            for du in 0..5 {
                depth.data[(v + dv - 2) * 320 + u + du - 2] = c[2];
            }
        }
    }
    let lifted = lift(&tracks, &mut |_| Ok(depth.clone()), &intr, &[pose], &[0.0; 3], &DepthFilter::default()).unwrap();
    for (a, b) in lifted[0].iter().zip(&world) {
        assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-4), "{a:?} vs {b:?}");
    }
    // a surface offset moves the point that far along the viewing ray, away from the camera
    let off = lift(&tracks, &mut |_| Ok(depth.clone()), &intr, &[pose], &[0.02, 0.0, 0.0], &DepthFilter::default()).unwrap();
    let d = |p: [f32; 3]| (0..3).map(|k| (p[k] - pose.translation[k]).powi(2)).sum::<f32>().sqrt();
    assert!((d(off[0][0]) - d(world[0]) - 0.02).abs() < 1e-4);
    // counts and sizes are checked
    assert!(lift(&tracks, &mut |_| Ok(depth.clone()), &intr, &[], &[0.0; 3], &DepthFilter::default()).is_err());
    let e = lift(&tracks, &mut |_| Ok(DepthMap::new(10, 10)), &intr, &[pose], &[0.0; 3], &DepthFilter::default()).unwrap_err();
    assert!(e.to_string().contains("frame 0: depth map 10×10, intrinsics 320×240"), "{e}");
}

#[test]
fn cleaning_fills_gaps_rejects_outliers_and_levels_the_ground() {
    // four feet stepping on a ground tilted 0.05 in x, trunk points 0.3 m above; frames 22–26
    // of foot 0 (stance) missing, a 0.5 m outlier at frame 40 of foot 1
    let plane = Plane { a: 0.05, b: 0.0, c: 0.1 };
    let t_n = 100;
    let mut pts: Vec<Vec<[f32; 3]>> = (0..t_n)
        .map(|t| {
            let x = 0.01 * t as f32;
            let mut r = vec![[x + 0.2, 0.0, plane.height(x + 0.2, 0.0) + 0.3], [x - 0.2, 0.0, plane.height(x - 0.2, 0.0) + 0.3]];
            for l in 0..4 {
                let (fx, fy) = (x + if l < 2 { 0.2 } else { -0.2 }, if l % 2 == 0 { -0.1 } else { 0.1 });
                let swing = ((t + 10 * l) % 20) >= 12;
                let lift = if swing { 0.06 * (((t + 10 * l) % 20 - 12) as f32 * std::f32::consts::PI / 8.0).sin() } else { 0.0 };
                r.push([fx, fy, plane.height(fx, fy) + lift]);
            }
            r
        })
        .collect();
    let truth = pts.clone();
    for row in pts.iter_mut().take(27).skip(22) {
        row[2] = [f32::NAN; 3];
    }
    pts[40][3][2] += 0.5;
    let cfg = CleanConfig { smooth_window: 0, clearance_factor: 1.5, ..Default::default() };
    let rep = clean(&mut pts, &[2, 3, 4, 5], &cfg).unwrap();
    assert_eq!((rep.missing_in, rep.outliers, rep.filled, rep.missing_out), (15, 1, 16, 0), "{rep:?}");
    assert!((rep.ground[0] - 0.05).abs() < 1e-3 && (rep.ground[2] - 0.1).abs() < 1e-3, "{rep:?}");
    for (t, (row, want)) in pts.iter().zip(&truth).enumerate() {
        for l in 0..4 {
            let h_true = want[2 + l][2] - plane.height(want[2 + l][0], want[2 + l][1]);
            let h = row[2 + l][2];
            // ground-frame height: stance at 0, swing × 1.5 (heights are along the normal,
            // which differs from the vertical by cos(atan 0.05) = 0.9988)
            assert!((h - 1.5 * h_true * 0.9988).abs() < 2e-3, "frame {t} foot {l}: {h} vs {h_true}");
        }
        let trunk = row[0][2];
        assert!((trunk - 0.3 * 0.9988).abs() < 2e-3, "frame {t}: trunk {trunk}");
    }
    assert!(clean(&mut pts, &[9], &cfg).is_err());
}
