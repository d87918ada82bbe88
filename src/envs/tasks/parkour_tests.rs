use super::*;
use crate::envs::Env;
use crate::envs::check::check_env;
use crate::envs::tasks::parkour::StudentCameras;
use crate::sim::BaseState;
use crate::sim::terrain::Block;
use rapier3d::prelude::Rotation;

fn cfg_for(skills: &[Skill]) -> ParkourConfig {
    let mut c = Parkour::default_config();
    c.sim.terrain = Terrain::Grid(parkour_terrain(10, skills, 8.0));
    c.randomization.enabled = false;
    c.observation_noise = false;
    c.curriculum.enabled = false;
    c.task.standing_episodes = 0.0;
    c
}

fn env_at(skill: Skill, level: usize) -> ParkourEnv {
    let mut e = ParkourEnv::new(cfg_for(&[skill])).unwrap();
    e.set_level(level);
    e.reset(Some(0));
    e
}

/// The surface height along the course's centre line at tile-local x.
fn profile(e: &ParkourEnv, dx: f32) -> f32 {
    let Some(&TileGeometry::Course { start, .. }) = e.core().tile_geometry() else { panic!("no course") };
    // start is 1 m into the tile: the tile centre is start.x + L/2 − 1
    e.sim().terrain().height(start.x + 3.0 + dx, start.y)
}

#[test]
fn every_skill_tile_has_its_obstacle_at_the_difficulty_it_was_given() {
    // at the hardest row, each course's parameter is the end of its default range
    for (skill, want) in [
        (Skill::Climb, 0.35),
        (Skill::ClimbDown, 0.45),
        (Skill::Jump, 0.5),
        (Skill::Tables, 0.3),
        (Skill::LowWall, 0.3),
        (Skill::Beams, 0.15),
        (Skill::SteppingStones, 0.25),
        (Skill::RockPile, 0.25),
        (Skill::Walk, 0.06),
    ] {
        let e = env_at(skill, 9);
        let Some(&TileGeometry::Course { skill: s, value, start, goal, depth }) = e.core().tile_geometry() else { panic!() };
        assert_eq!(s, skill);
        assert!((value - want).abs() < 1e-5, "{}: {value} vs {want}", skill.name());
        assert!((goal.x - start.x - 6.0).abs() < 1e-5 && goal.y == start.y);
        let pit = matches!(skill, Skill::Jump | Skill::Beams | Skill::SteppingStones);
        assert_eq!(depth > 0.0, pit, "{}", skill.name());
        match skill {
            Skill::Climb => {
                assert_eq!(profile(&e, -0.05), 0.0);
                assert!((profile(&e, 0.05) - want).abs() < 1e-6);
                assert!((goal.z - want).abs() < 1e-6 && start.z == 0.0);
            }
            Skill::ClimbDown => {
                assert!((profile(&e, -0.05) - want).abs() < 1e-6 && profile(&e, 0.05) == 0.0);
                assert!((start.z - want).abs() < 1e-6);
            }
            Skill::Jump => {
                assert_eq!(profile(&e, 0.0), -1.0);
                assert_eq!(profile(&e, 0.26), 0.0);
                assert_eq!(profile(&e, -0.26), 0.0);
            }
            Skill::LowWall => {
                assert!((profile(&e, 0.0) - want).abs() < 1e-6);
                assert_eq!(profile(&e, 0.15), 0.0);
            }
            Skill::Tables => {
                assert!((profile(&e, 0.5) - want).abs() < 1e-6);
                assert_eq!(profile(&e, 0.7), 0.0);
            }
            Skill::Beams => {
                let t = e.sim().terrain();
                let y = start.y;
                let x = start.x + 3.0;
                assert_eq!(t.height(x, y + 0.07), 0.0, "on the beam");
                assert_eq!(t.height(x, y + 0.08), -1.0, "beside the beam");
                assert_eq!(t.height(start.x, y + 1.5), 0.0, "the start platform is wide");
            }
            Skill::SteppingStones => {
                // along the centre line: stones and pit alternate, and the pit is never longer than
                // a gap (+ jitter), also between the platforms and the first and last stones
                let mut run = 0.0f32;
                let mut longest = 0.0f32;
                let mut k = -3.0;
                while k < 3.0 {
                    if profile(&e, k) < -0.5 {
                        run += 0.01;
                        longest = longest.max(run);
                    } else {
                        run = 0.0;
                    }
                    k += 0.01;
                }
                assert!(longest > 0.1 && longest < 0.25 * 1.5 + 0.02, "longest pit run {longest}");
            }
            Skill::RockPile => {
                let top = (-200..200).map(|i| profile(&e, i as f32 * 0.01)).fold(0.0f32, f32::max);
                assert!(top > 0.1 && top <= want + 1e-6, "pile top {top}");
            }
            Skill::Walk => {
                let top = (-250..250).map(|i| profile(&e, i as f32 * 0.01)).fold(0.0f32, f32::max);
                assert!(top > 0.0 && top <= want + 1e-6, "roughness top {top}");
            }
            Skill::Line | Skill::Line2 => unreachable!(),
        }
        // the easiest row is (nearly) flat along the line the robot walks
        let easy = env_at(skill, 0);
        let Some(&TileGeometry::Course { value, .. }) = easy.core().tile_geometry() else { panic!() };
        let def = skill.default_course();
        let lo = match def {
            Course::Walk { roughness } => roughness.0,
            Course::Climb { height } | Course::ClimbDown { height } => height.0,
            Course::Jump { gap, .. } => gap.0,
            Course::Tables { height, .. } | Course::RockPile { height, .. } | Course::LowWall { height, .. } => height.0,
            Course::Beams { width, .. } => width.0,
            Course::SteppingStones { gap, .. } => gap.0,
            Course::Line { .. } | Course::Line2 { .. } => unreachable!(),
        };
        assert!((value - lo).abs() < 1e-6, "{}: row 0 value {value} vs {lo}", skill.name());
    }
}

#[test]
fn the_easiest_pit_courses_have_small_gaps_and_shallow_pits() {
    // row 0: 5 cm gaps, also between the platforms and the first and last stones; sampled
    // along the centre line (a column of stones runs along it)
    let pit_runs_at = |skill: Skill, length: f32, row: usize| {
        let map = Terrain::Grid(parkour_terrain(10, &[skill], length)).build().unwrap();
        let t = map.tile(row, 0).unwrap();
        let (mut run, mut longest, mut total) = (0.0f32, 0.0f32, 0.0f32);
        for i in (-50 * length as i32)..(50 * length as i32) {
            if map.height(t.origin.x + i as f32 * 0.01, t.origin.y) < -0.05 {
                run += 0.01;
                total += 0.01;
                longest = longest.max(run);
            } else {
                run = 0.0;
            }
        }
        (longest, total)
    };
    let pit_runs = |skill: Skill, length: f32| pit_runs_at(skill, length, 0);
    let (longest, _) = pit_runs(Skill::SteppingStones, 8.0);
    assert!(longest > 0.02 && longest <= 0.05 * 1.5 + 0.015, "longest pit run {longest} at the easiest row");
    // on every row the robot's line crosses stones, gaps no longer than the row's (+ jitter)
    let Course::SteppingStones { gap, .. } = Skill::SteppingStones.default_course() else { unreachable!() };
    for row in 0..10 {
        let g = gap.0 + (gap.1 - gap.0) * row as f32 / 9.0;
        let (longest, total) = pit_runs_at(Skill::SteppingStones, 8.0, row);
        assert!(longest <= 1.5 * g + 0.015 && total < 3.0, "row {row}: longest pit run {longest}, {total} m of pit");
    }
    // the parkour line at d = 0: the 5 cm gap and four 5 cm gaps around three stones
    let (longest, total) = pit_runs(Skill::Line, 12.0);
    assert!(longest <= 0.05 * 1.5 + 0.015 && total < 5.0 * 0.075 + 0.02, "line: longest {longest}, total {total}");
    // the beams' and the stones' pits are shallow on the easiest rows, full from d = 0.3 on
    for skill in [Skill::Beams, Skill::SteppingStones] {
        let map = Terrain::Grid(parkour_terrain(10, &[skill], 8.0)).build().unwrap();
        let depth = |row: usize| match map.tile(row, 0).unwrap().geometry {
            TileGeometry::Course { depth, .. } => depth,
            _ => panic!(),
        };
        let d: Vec<f32> = (0..10).map(depth).collect();
        assert!((d[0] - 0.1).abs() < 1e-6 && d[1] > d[0] && d[2] > d[1], "{}: {d:?}", skill.name());
        assert!(d[3..].iter().all(|&x| (x - 1.0).abs() < 1e-6), "{}: {d:?}", skill.name());
        let t = map.tile(0, 0).unwrap();
        assert!((map.height(t.origin.x, t.origin.y + 1.9) + 0.1).abs() < 1e-6, "{}: the easiest pit floor", skill.name());
    }
}

#[test]
fn colliders_realise_the_height_query() {
    // a ray straight down through every course meets the colliders at the queried height
    use rapier3d::prelude::*;
    for skill in Skill::EXPERTS {
        let map = Terrain::Grid(parkour_terrain(3, &[skill], 8.0)).build().unwrap();
        let mut bodies = RigidBodySet::new();
        let mut colliders = ColliderSet::new();
        for c in map.colliders() {
            colliders.insert(c);
        }
        let _ = &mut bodies;
        let t = map.tile(2, 0).unwrap();
        for i in 0..80 {
            // off the block boundaries (every 0.05 m), where the query and a ray may pick either side
            let (x, y) = (t.origin.x - 3.97 + i as f32 * 0.1, t.origin.y + 0.013 + 0.1 * (i % 7) as f32);
            let want = map.height(x, y);
            let ray = Ray::new(Vector::new(x, y, 5.0), Vector::new(0.0, 0.0, -1.0));
            let hit =
                colliders.iter().filter_map(|(_, c)| c.shape().cast_ray(c.position(), &ray, 100.0, true)).fold(f32::INFINITY, f32::min);
            assert!((5.0 - hit - want).abs() < 1e-4, "{} at ({x}, {y}): ray {} vs height {want}", skill.name(), 5.0 - hit);
        }
    }
}

#[test]
fn the_parkour_line_chains_wall_gap_table_and_stones() {
    let mut g = parkour_terrain(2, &[Skill::Line], 14.0);
    g.tiles[0].kind = TileKind::Parkour(Course::Line { scale: 1.0 });
    let map = Terrain::Grid(g).build().unwrap();
    let t = map.tile(1, 0).unwrap();
    let Some(TileGeometry::Course { start, goal, .. }) = Some(t.geometry.clone()) else { panic!() };
    assert!((goal.x - start.x - 12.0).abs() < 1e-5);
    let h = |dx: f32| map.height(t.origin.x + dx, t.origin.y);
    // x0 = −7 + 2.5 = −4.5: wall at [−4.0, −3.8), gap from −2.5, table at [−1, 0.2), stones from 0.5
    assert!((h(-3.9) - 0.3).abs() < 1e-6, "wall {}", h(-3.9));
    assert_eq!(h(-2.4), -1.0, "gap");
    assert!((h(-0.5) - 0.3).abs() < 1e-6, "table {}", h(-0.5));
    assert!((0..300).any(|i| h(0.5 + i as f32 * 0.01) < -0.5), "stones over a pit");
    // a line in a short tile is refused, naming the field
    let mut short = parkour_terrain(2, &[Skill::Line], 8.0);
    short.tiles[0].kind = TileKind::Parkour(Course::Line { scale: 1.0 });
    let err = Terrain::Grid(short).build().err().unwrap().to_string();
    assert!(err.contains("terrain.tile_length"), "{err}");
}

#[test]
fn the_second_line_chains_rocks_platform_and_beam() {
    let map = Terrain::Grid(parkour_terrain(10, &[Skill::Line2], 12.0)).build().unwrap();
    let t = map.tile(9, 0).unwrap();
    let Some(TileGeometry::Course { start, goal, value, .. }) = Some(t.geometry.clone()) else { panic!() };
    assert!((goal.x - start.x - 10.0).abs() < 1e-5);
    assert!((value - 1.0).abs() < 1e-6, "difficulty {value}");
    let h = |dx: f32, dy: f32| map.height(t.origin.x + dx, t.origin.y + dy);
    // x0 = −6 + 2.5 = −3.5: rocks over [−3.5, −1.5), platform [−1, 1.5), beam [2.3, 4.3)
    let rock = (0..200).map(|i| h(-3.5 + i as f32 * 0.01, 0.0)).fold(0.0f32, f32::max);
    let top = 0.25; // the rock pile's range at d = 1
    assert!(rock > 0.0 && rock <= top + 1e-6, "rocks {rock}");
    assert!((h(0.0, 0.0) - 0.35).abs() < 1e-5, "platform {}", h(0.0, 0.0));
    let w = 0.15; // the beam's width at d = 1
    assert_eq!(h(3.3, 0.0), 0.0, "beam");
    assert_eq!(h(3.3, 0.5 * w + 0.02), -1.0, "pit beside the beam");
    assert_eq!(h(5.0, 0.0), 0.0, "ground at the goal");
    assert!(Skill::from_name("parkour_line_2") == Some(Skill::Line2));
}

#[test]
fn a_robot_stands_at_the_start_of_the_parkour_line() {
    let mut c = cfg_for(&[Skill::Line]);
    c.sim.terrain = Terrain::Grid(parkour_terrain(10, &[Skill::Line], 12.0));
    c.episode_length_s = 16.0;
    let mut e = ParkourEnv::new(c).unwrap();
    e.set_level(7);
    e.reset(Some(2));
    let [gx, _, _] = e.task().goal();
    assert!((gx - e.sim().base_state().position.x - 10.0).abs() < 1e-3, "10 m from start to goal");
    for k in 0..100 {
        assert!(!e.step(&[0.0; 12]).terminated, "fell at step {k} while standing at the start");
    }
}

#[test]
fn bad_course_parameters_name_the_field() {
    let mut g = parkour_terrain(2, &[Skill::Jump], 8.0);
    g.tiles[0].kind = TileKind::Parkour(Course::Jump { gap: (0.1, f32::NAN), depth: 1.0 });
    let err = Terrain::Grid(g).build().err().unwrap().to_string();
    assert!(err.contains("terrain.tiles[0].kind.gap"), "{err}");
    let mut c = cfg_for(&[Skill::Walk]);
    c.task.reach_radius = 0.0;
    let err = ParkourEnv::new(c).err().unwrap().to_string();
    assert!(err.contains("task.reach_radius"), "{err}");
    let mut c = cfg_for(&[Skill::Walk]);
    c.sim.terrain = Terrain::Flat { z: 0.0 };
    assert!(ParkourEnv::new(c).err().unwrap().to_string().contains("sim.terrain"));
    // TOML names the variant and its fields
    let kind: TileKind = toml::from_str::<toml::Table>("k = { Parkour = { Jump = { gap = [0.1, 0.4], depth = 1.0 } } }").unwrap()["k"]
        .clone()
        .try_into()
        .unwrap();
    assert_eq!(kind, TileKind::Parkour(Course::Jump { gap: (0.1, 0.4), depth: 1.0 }));
    let _ = Block { x0: 0.0, x1: 1.0, y0: 0.0, y1: 1.0, top: 0.0 };
}

#[test]
fn goal_observation_and_time_to_go() {
    let mut e = env_at(Skill::Walk, 0);
    let terms = e.observation_terms();
    let goal = terms.iter().find(|t| t.name == "goal").expect("goal term");
    let o = e.reset(Some(1));
    let g = &o[goal.start..goal.start + goal.len];
    // 6 m ahead (up to the spawn noise), heading error within the spawn noise, all the time left
    let dist = g[0].hypot(g[1]);
    assert!((dist - 6.0).abs() < 0.25, "goal {g:?}");
    assert!(g[2].abs() < 0.31 && g[3] > 0.95, "{g:?}");
    assert!((g[4] - 1.0).abs() < 1e-6, "{g:?}");
    // the command points at the goal at the approach speed
    let c = e.command();
    assert!((c[0].hypot(c[1]) - 1.0).abs() < 1e-3 && c[0] > 0.9, "{c:?}");
    let steps = 50;
    let mut last = o;
    for _ in 0..steps {
        last = e.step(&[0.0; 12]).obs;
    }
    let t = last[goal.start + 4];
    let want = 1.0 - steps as f32 * 0.02 / 10.0;
    assert!((t - want).abs() < 1e-5, "time left {t} vs {want}");
}

#[test]
fn a_standing_episode_targets_the_start_and_keeps_the_level() {
    let mut c = cfg_for(&[Skill::Climb]);
    c.task.standing_episodes = 1.0;
    c.curriculum.enabled = true;
    let mut e = ParkourEnv::new(c).unwrap();
    e.set_level(4);
    e.reset(Some(3));
    let [gx, gy, heading] = e.task().goal();
    let b = e.sim().base_state();
    assert!((b.position.x - gx).abs() < 1e-4 && (b.position.y - gy).abs() < 1e-4 && heading == 0.0);
    // a stop command (up to the turn toward heading 0) and, standing still, no waiting penalty
    let cmd = e.command();
    assert!(cmd[0].abs() < 1e-6 && cmd[1].abs() < 1e-6, "{cmd:?}");
    let q = vec![0.0; 12];
    for _ in 0..80 {
        assert!(!e.step(&q).terminated);
    }
    assert!(e.task().succeeded(), "standing at the start is this episode's goal");
    assert!(matches!(e.task().level_change(e.core()), LevelChange::Stay), "a standing success is no promotion");
}

#[test]
fn the_approach_command_keeps_a_floor_speed_outside_the_target_radius() {
    // outside the 0.25 m radius: the distance clamped to [0.5, 1] m/s; inside it: the distance
    for behind in [3.0f32, 0.8, 0.4, 0.3, 0.15] {
        let mut e = env_at(Skill::Walk, 0);
        let [gx, gy, _] = e.task().goal();
        let z = e.core().spawn_height(gx - behind, gy, 0.0);
        e.core_mut().place(BaseState::at(Vector::new(gx - behind, gy, z)));
        e.step(&[0.0; 12]);
        let dist = {
            let b = e.sim().base_state();
            (gx - b.position.x).hypot(gy - b.position.y)
        };
        let c = e.command();
        let speed = c[0].hypot(c[1]);
        let want = if dist > 0.25 { dist.clamp(0.5, 1.0) } else { dist };
        assert!((speed - want).abs() < 0.02, "{behind} m behind (now {dist:.3}): speed {speed} vs {want}");
    }
}

#[test]
fn a_robot_placed_at_the_goal_succeeds_and_one_at_the_start_does_not() {
    let mut e = env_at(Skill::Climb, 4);
    let [gx, gy, _] = e.task().goal();
    let z = e.core().spawn_height(gx, gy, 0.0);
    e.core_mut().place(BaseState::at(Vector::new(gx, gy, z)));
    let q = vec![0.0; 12];
    let mut terms_at = [0.0f32; 24];
    for _ in 0..60 {
        let st = e.step(&q);
        assert!(!st.terminated, "fell at the goal");
        terms_at.copy_from_slice(&st.info.terms);
    }
    assert!(e.task().succeeded() && e.task().held() >= 1.0);
    assert_eq!(e.command()[0], 0.0);
    let dont_wait = PARKOUR_TERMS.iter().position(|t| *t == "dont_wait").unwrap();
    assert_eq!(terms_at[dont_wait], 0.0, "no waiting penalty at the target");
    let mut s = env_at(Skill::Climb, 4);
    for _ in 0..60 {
        let st = s.step(&q);
        terms_at.copy_from_slice(&st.info.terms);
    }
    assert!(!s.task().succeeded());
    assert!(terms_at[dont_wait] < 0.0, "standing at the start is waiting");
}

#[test]
fn a_fall_past_half_way_moves_down_and_a_time_out_there_stays() {
    // flat course (walk), level 4: placed at 70 % of the course, upright (a time-out there
    // keeps the level) and then flipped (a fall there moves down)
    let mut e = env_at(Skill::Walk, 4);
    let [gx, gy, _] = e.task().goal();
    let Some(&TileGeometry::Course { start, .. }) = e.core().tile_geometry() else { panic!() };
    let x = start.x + 0.7 * (gx - start.x);
    let z = e.core().spawn_height(x, gy, 0.0);
    e.core_mut().place(BaseState::at(Vector::new(x, gy, z)));
    let q = vec![0.0; 12];
    for _ in 0..5 {
        assert!(!e.step(&q).terminated);
    }
    assert!(e.task().progress() > 0.6 * (gx - start.x) && !e.task().succeeded());
    assert_eq!(e.task().level_change(e.core()), LevelChange::Stay, "upright past half way");
    let flipped = BaseState { orientation: Rotation::from_rotation_x(std::f32::consts::PI), ..BaseState::at(Vector::new(x, gy, 0.5)) };
    e.core_mut().place(flipped);
    let mut ended = false;
    for _ in 0..100 {
        if e.step(&q).terminated {
            ended = true;
            break;
        }
    }
    assert!(ended && e.core().fell());
    assert_eq!(e.task().level_change(e.core()), LevelChange::Down, "a fall past half way");
}

#[test]
fn a_blown_up_episode_moves_no_level() {
    // an episode that just began ends by a failed simulation: short of half the course,
    // which would move it down if the curriculum judged it
    for kick in [5000.0, f32::NAN] {
        let mut c = cfg_for(&[Skill::Climb]);
        c.curriculum.enabled = true;
        let mut e = ParkourEnv::new(c).unwrap();
        e.set_level(4);
        e.reset(Some(0));
        let s = e.sim().base_state();
        e.core_mut().sim.set_base_velocity(Vector::new(kick, 0.0, 0.0), s.ang_vel);
        assert!(e.step(&[0.0; 12]).info.failed, "kick {kick}: the sim fails");
        e.reset(None);
        assert_eq!(e.core().level, Some(4), "kick {kick}");
    }
}

#[test]
fn falling_into_a_pit_ends_the_episode() {
    let mut e = env_at(Skill::Jump, 9);
    let [gx, _, _] = e.task().goal();
    let Some(&TileGeometry::Course { start, .. }) = e.core().tile_geometry() else { panic!() };
    // above the middle of the gap
    let x = 0.5 * (start.x + gx);
    e.core_mut().place(BaseState::at(Vector::new(x, start.y, 0.35)));
    let q = vec![0.0; 12];
    let mut ended = false;
    for _ in 0..50 {
        if e.step(&q).terminated {
            ended = true;
            break;
        }
    }
    assert!(ended, "the fall into the gap did not end the episode");
}

#[test]
fn parkour_env_passes_check_env_and_resumes_exactly() {
    // the curriculum level is persistent state that a reset does not restore (check_env
    // replays a session from the same seed): check with it held fixed
    let mut c = Parkour::default_config();
    c.curriculum.enabled = false;
    c.episode_length_s = 2.0;
    let mut e = ParkourEnv::new(c.clone()).unwrap();
    check_env(&mut e).unwrap();
    let c = Parkour::default_config();
    // save in the middle of an episode, continue in a second env: same observations
    let mut a = ParkourEnv::with_index(c.clone(), 3).unwrap();
    a.reset(Some(5));
    let acts: Vec<Vec<f32>> = (0..40).map(|k| (0..12).map(|j| ((k * 7 + j) as f32 * 0.37).sin() * 0.5).collect()).collect();
    for a_ in &acts[..20] {
        a.step(a_);
    }
    let state = a.save_state().unwrap().unwrap();
    let mut b = ParkourEnv::with_index(c, 3).unwrap();
    b.load_state(&state).unwrap();
    for a_ in &acts[20..] {
        let (x, y) = (a.step(a_), b.step(a_));
        assert_eq!(x.obs, y.obs);
        assert_eq!(x.reward.to_bits(), y.reward.to_bits());
    }
}

fn student_cfg(skills: &[Skill]) -> ParkourConfig {
    with_student(cfg_for(skills), StudentCameras::default())
}

#[test]
fn the_student_sees_depth_and_the_teacher_sees_the_expert_observation() {
    let cams = StudentCameras::default();
    let mut s = ParkourEnv::new(student_cfg(&[Skill::Climb, Skill::Jump])).unwrap();
    let mut x = ParkourEnv::new(cfg_for(&[Skill::Climb, Skill::Jump])).unwrap();
    let (so, xo) = (s.reset(Some(4)), x.reset(Some(4)));
    let shared = 12 + 2 * 12 + 12;
    assert_eq!(so.len(), shared + 5 + cams.len());
    assert_eq!(xo.len(), shared + 5 + 21 * 11);
    // the teacher observation is the expert's actor observation (noise off in both)
    let ts = s.teacher_space().expect("a student env has a teacher observation");
    assert_eq!(ts.dim(), xo.len());
    assert!(x.teacher_space().is_none());
    let mut t = vec![0.0; ts.dim()];
    let q = vec![0.1f32; 12];
    for k in 0..7 {
        s.teacher_obs_into(&mut t);
        let o = if k == 0 { xo.clone() } else { x.step(&q).obs };
        if k > 0 {
            s.step(&q);
            s.teacher_obs_into(&mut t);
        }
        assert_eq!(t, o, "step {k}");
    }
    // the critic reads the expert's part, the privileged extras and the scan, but no images
    let nf = 4;
    assert_eq!(s.privileged_space().unwrap().dim(), shared + 5 + 2 * nf + 3 + 21 * 11);
    let mut p = vec![0.0; s.privileged_space().unwrap().dim()];
    s.privileged_obs_into(&mut p);
    s.teacher_obs_into(&mut t);
    assert_eq!(p[..shared + 5], t[..shared + 5]);
    assert_eq!(p[shared + 5 + 2 * nf + 3..], t[shared + 5..]);
    // env 0 holds the climb column, env 1 the jump column
    assert_eq!(s.expert_index(), Some(1));
    let j = ParkourEnv::with_index(student_cfg(&[Skill::Climb, Skill::Jump]), 1).unwrap();
    assert_eq!(j.expert_index(), Some(3));
    // depth in [0, far], mostly returns of the ground ahead
    let img = &so[shared + 5..];
    assert!(img.iter().all(|d| (0.0..=cams.far + 1e-3).contains(d)));
    let front = &img[..cams.width * cams.height];
    let returns = front.iter().filter(|d| **d > 0.0 && **d < cams.far).count();
    assert!(returns > front.len() / 2, "{returns} of {} front pixels hit something", front.len());
}

#[test]
fn the_critic_map_is_a_wider_coarser_scan_at_the_end_of_the_privileged_observation() {
    use crate::envs::legged::MapGrid;
    let plain = ParkourEnv::new(cfg_for(&[Skill::Walk])).unwrap();
    let mut c = cfg_for(&[Skill::Walk]);
    c.height_scan.critic_map = Some(MapGrid { nx: 11, ny: 5, step: 0.2 });
    let mut e = ParkourEnv::new(c.clone()).unwrap();
    e.set_level(9);
    let o = e.reset(Some(3));
    let (d0, d) = (plain.privileged_space().unwrap().dim(), e.privileged_space().unwrap().dim());
    assert_eq!(d, d0 + 55);
    let mut p = vec![0.0; d];
    e.privileged_obs_into(&mut p);
    assert_eq!(p[..o.len()], o[..], "the actor's observation first (noise off)");
    // map point (i, j) lies where scan point (10 + 2(i − 5), 5 + 2(j − 2)) does
    let scan = &o[o.len() - 21 * 11..];
    let map = &p[d0..];
    let mut same = 0;
    for i in 0..11 {
        for j in 0..5 {
            let k = (10 + 2 * (i - 5) as isize) as usize * 11 + (5 + 2 * (j as isize - 2)) as usize;
            same += usize::from((map[i * 5 + j] - scan[k]).abs() < 1e-5);
        }
    }
    assert!(same >= 53, "{same} of 55 map points match the scan");
    assert!(map.iter().any(|&v| (v - map[0]).abs() > 1e-3), "the rough course shows in the map");
    // the mirror flips the map across (j ↦ ny − 1 − j), like the scan
    let m = e.mirror().unwrap().privileged.unwrap();
    for k in 0..55 {
        assert_eq!(m.src[d0 + k], d0 + k / 5 * 5 + 4 - k % 5);
    }
    // a bad grid is refused, naming the field
    c.height_scan.critic_map = Some(MapGrid { nx: 0, ny: 5, step: 0.2 });
    let err = ParkourEnv::new(c).err().unwrap().to_string();
    assert!(err.contains("height_scan.critic_map"), "{err}");
}

#[test]
fn student_images_refresh_every_update_every_steps_and_resume_exactly() {
    let c = student_cfg(&[Skill::Walk]);
    let mut e = ParkourEnv::new(c.clone()).unwrap();
    e.reset(Some(2));
    let shared = 12 + 2 * 12 + 12 + 5;
    let acts: Vec<Vec<f32>> = (0..16).map(|k| (0..12).map(|j| ((k * 5 + j) as f32 * 0.7).sin() * 0.4).collect()).collect();
    let imgs: Vec<Vec<f32>> = acts[..11].iter().map(|a| e.step(a).obs[shared..].to_vec()).collect();
    // steps 1..4 show the image rendered at step 0; step 5 a new one
    for k in 1..4 {
        assert_eq!(imgs[k], imgs[0], "step {}", k + 1);
    }
    assert_ne!(imgs[4], imgs[3], "the image of step 5 is a new rendering");
    let state = e.save_state().unwrap().unwrap();
    let mut r = ParkourEnv::new(c).unwrap();
    r.load_state(&state).unwrap();
    for a in &acts[11..] {
        assert_eq!(e.step(a).obs, r.step(a).obs);
    }
}

#[test]
fn depth_degradation_is_seeded_drops_edges_and_holes_and_keeps_flat_regions() {
    use crate::sim::DepthDegradation;
    let (w, h) = (32, 24);
    // a step edge: the left half at 1 m, the right half at 2 m
    let img: Vec<f32> = (0..w * h).map(|i| if i % w < w / 2 { 1.0 } else { 2.0 }).collect();
    let mut none = img.clone();
    DepthDegradation::none().apply(&mut none, w, h, 0.3, 7);
    assert_eq!(none, img);
    let d = DepthDegradation { blur_sigma: 0.0, noise_std: 0.0, hole_threshold: 1.0, edge_drop: 1.0, ..DepthDegradation::default() };
    let mut a = img.clone();
    d.apply(&mut a, w, h, 0.0, 1);
    for v in 0..h {
        for u in 0..w {
            let edge = u == w / 2 - 1 || u == w / 2;
            assert_eq!(a[v * w + u] == 0.0, edge, "({u}, {v})");
        }
    }
    let full = DepthDegradation::default();
    let (mut b, mut c) = (img.clone(), img.clone());
    full.apply(&mut b, w, h, 1.5, 9);
    full.apply(&mut c, w, h, 1.5, 9);
    assert_eq!(b, c, "same seed and time, same image");
    let holes = DepthDegradation {
        hole_threshold: 0.2,
        edge_drop: 0.0,
        edge_shuffle: 0.0,
        blur_sigma: 0.0,
        noise_std: 0.0,
        ..DepthDegradation::default()
    };
    let mut flat = vec![1.5f32; 64 * 48];
    holes.apply(&mut flat, 64, 48, 0.0, 3);
    let zeros = flat.iter().filter(|x| **x == 0.0).count();
    assert!(zeros > 20 && zeros < 64 * 48 / 2, "{zeros} hole pixels");
    assert!(flat.iter().all(|x| *x == 0.0 || *x == 1.5), "holes only zero pixels");
    // blur keeps a constant region constant (holes are not averaged in)
    let blur = DepthDegradation { blur_sigma: 1.0, ..holes.clone() };
    let mut f2 = vec![1.5f32; 64 * 48];
    blur.apply(&mut f2, 64, 48, 0.0, 3);
    assert!(f2.iter().all(|x| *x == 0.0 || (x - 1.5).abs() < 1e-5));
}

#[test]
fn a_ppo_runner_trains_a_recurrent_image_actor_on_the_student_env_and_reloads_it() {
    use crate::algos::{ActorCritic, InferScratch, Runner, TrainConfig};
    use crate::nets::Module;
    use crate::nets::{ConvEncoderConfig, ImageInput, RnnKind};
    let cams = StudentCameras::default();
    let env = student_cfg(&[Skill::Climb]);
    let mut c = TrainConfig::default();
    c.runner.num_envs = 2;
    c.runner.progress = false;
    let encoder = ConvEncoderConfig {
        in_channels: 1,
        height: cams.height,
        width: cams.width,
        channels: vec![2],
        kernels: vec![5],
        strides: vec![4],
        hidden: vec![8],
        latent: 4,
        ..ConvEncoderConfig::default()
    };
    c.ppo.num_steps_per_env = 6;
    c.ppo.num_mini_batches = 2;
    c.ppo.actor_hidden_dims = vec![8];
    c.ppo.critic_hidden_dims = vec![8];
    c.ppo.rnn_type = Some(RnnKind::Lstm);
    c.ppo.rnn_hidden_dim = 8;
    c.ppo.actor_images = Some(ImageInput { count: cams.mounts.len(), encoder });
    let mut r = Runner::new(c, |i| ParkourEnv::with_index(env.clone(), i).unwrap()).unwrap();
    assert_eq!(r.ppo.policy.critic_dim, ParkourEnv::new(env.clone()).unwrap().privileged_space().unwrap().dim());
    let before: Vec<_> = r.ppo.policy.named_tensors().into_iter().filter(|(n, _)| n.starts_with("encoder")).collect();
    for _ in 0..2 {
        let s = r.iterate(std::time::Instant::now()).unwrap();
        // the update's sequence forward over the stored images and states sees the rollout's policy
        assert!(s.first_ratio_dev < 1e-4, "first ratio off by {}", s.first_ratio_dev);
    }
    let after: Vec<_> = r.ppo.policy.named_tensors().into_iter().filter(|(n, _)| n.starts_with("encoder")).collect();
    assert!(!before.is_empty() && before.iter().zip(&after).any(|(a, b)| a.1.data() != b.1.data()), "PPO trains the encoder");
    let back = ActorCritic::from_checkpoint(&r.checkpoint().unwrap()).unwrap();
    assert_eq!((back.obs_dim, back.critic_dim), (r.ppo.policy.obs_dim, r.ppo.policy.critic_dim));
    let o = ParkourEnv::new(env).unwrap().reset(Some(1));
    let s = r.ppo.policy.state_dims().0;
    let (mut h1, mut h2) = (vec![0.0; s], vec![0.0; s]);
    let (mut s1, mut s2) = (InferScratch::default(), InferScratch::default());
    assert_eq!(
        back.actor_infer(&o, 1, &mut h1, &mut s1).unwrap(),
        r.ppo.policy.actor_infer(&o, 1, &mut h2, &mut s2).unwrap(),
        "the checkpoint rebuilds the image actor"
    );
    assert!(crate::deploy::actor_to_onnx(&back, &[]).is_err(), "export says it cannot");
}

/// The expert's PPO (MLP on the height scan, mirrored copies in the batch) sees at its first
/// minibatch the policy that collected the rollout: the KL that the adaptive schedule reads
/// comes from the update's own steps, not from a mismatch of stored and recomputed means.
#[test]
fn the_expert_update_starts_from_the_rollout_policy() {
    use crate::algos::{Runner, SymmetryConfig, TrainConfig};
    let mut c = TrainConfig::default();
    c.runner.num_envs = 2;
    c.runner.progress = false;
    c.ppo.num_steps_per_env = 8;
    c.ppo.num_mini_batches = 2;
    c.ppo.actor_hidden_dims = vec![16];
    c.ppo.critic_hidden_dims = vec![16];
    c.ppo.symmetry = Some(SymmetryConfig::default());
    let env = cfg_for(&[Skill::SteppingStones]);
    let mut r = Runner::new(c, |i| ParkourEnv::with_index(env.clone(), i).unwrap()).unwrap();
    for _ in 0..3 {
        let s = r.iterate(std::time::Instant::now()).unwrap();
        assert!(s.first_ratio_dev < 1e-5, "first ratio off by {}", s.first_ratio_dev);
        assert!(s.kl > 0.0, "the update moved the policy");
    }
}

/// A flat-walking policy warm-starts an expert (the goal values and the height scan are new
/// inputs): the actor's inputs are matched by name, the new ones start at zero weight, so
/// the expert at first walks exactly as the walk policy does on the shared proprioception.
#[test]
fn a_walk_policy_warm_starts_an_expert_by_input_name() {
    use crate::algos::{InferScratch, InputMatch, Runner, TrainConfig};
    use crate::envs::tasks::walk::{Walk, WalkEnv};
    let mut c = TrainConfig::default();
    c.runner.num_envs = 1;
    c.runner.progress = false;
    c.ppo.actor_hidden_dims = vec![16];
    c.ppo.critic_hidden_dims = vec![16];
    let mut walk_cfg = Walk::default_config();
    walk_cfg.observation_noise = false;
    let walk = Runner::new(c.clone(), |_| WalkEnv::new(walk_cfg.clone()).unwrap()).unwrap();
    let ck = walk.checkpoint().unwrap();
    c.runner.seed = 1;
    let env = cfg_for(&[Skill::Walk]);
    let mut expert = Runner::new(c, |i| ParkourEnv::with_index(env.clone(), i).unwrap()).unwrap();
    let walk_names = crate::envs::feature_names(&walk.env.observation_terms());
    let names = crate::envs::feature_names(&expert.env.observation_terms());
    let (nw, np) = (walk_names.len(), names.len());
    let m = expert.init_weights(&ck).unwrap().expect("matched by name");
    assert_eq!(m, InputMatch { matched: nw, new: np - nw, unused: vec![] });
    let o = ParkourEnv::new(env).unwrap().reset(Some(2));
    let sub: Vec<f32> = walk_names.iter().map(|n| o[names.iter().position(|m| m == n).unwrap()]).collect();
    let (mut s1, mut s2) = (InferScratch::default(), InferScratch::default());
    let (mut a1, mut a2) = (vec![0.0; 12], vec![0.0; 12]);
    walk.ppo.policy.act_deterministic(&sub, 1, &mut [], &mut s1, &mut a1).unwrap();
    expert.ppo.policy.act_deterministic(&o, 1, &mut [], &mut s2, &mut a2).unwrap();
    for (a, b) in a1.iter().zip(&a2) {
        assert!((a - b).abs() < 1e-5, "{a1:?} vs {a2:?}");
    }
    // the same width under other names (here the walk layout reversed) is matched by name
    // too, not loaded column for column
    let mut reversed = ck.clone();
    let rev: Vec<String> = walk_names.iter().rev().cloned().collect();
    reversed.metadata["actor_obs"] = serde_json::json!(rev);
    let mut again = Runner::new(walk.config.clone(), |_| WalkEnv::new(walk_cfg.clone()).unwrap()).unwrap();
    assert_eq!(again.init_weights(&reversed).unwrap(), Some(InputMatch { matched: nw, new: 0, unused: vec![] }));
    let w = |r: &Runner<WalkEnv>| r.ppo.policy.actor.layers[0].weight.value.data().to_vec();
    let (a, b) = (w(&walk), w(&again));
    for (ra, rb) in a.chunks_exact(nw).zip(b.chunks_exact(nw)) {
        assert!(ra.iter().rev().eq(rb.iter()), "columns reversed");
    }
    // a checkpoint without the names is refused, saying so
    let mut old = ck.clone();
    old.metadata.as_object_mut().unwrap().remove("actor_obs");
    let err = expert.init_weights(&old).expect_err("no names").to_string();
    assert!(err.contains("metadata.actor_obs"), "{err}");
}
