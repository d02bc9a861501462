//! Scenes, scene perception and heuristic navigation, end to end: generated apartments, GLB round
//! trips, obstacle maps, routes that never enter obstacles, snapping, unreachable goals, dynamic
//! objects, the 100-pair evaluation and the command-line contract.

use std::process::Command;

use bevy::math::{Affine3A, Vec2, Vec3};
use bevy_hosig::nav::astar::{MIN_SNAP_REGION, snap_to_free, snap_to_free_in};
use bevy_hosig::nav::path::polyline_clearance;
use bevy_hosig::nav::{
    Cell, FloorHeight, KeyPoint, MapConfig, NavError, NavScene, Neighbours, ObstacleMap, PathConfig, PlannerConfig,
    Route, plan_route, segment_box_distance,
};
use bevy_hosig::procedural::{Apartment, ApartmentConfig, generate_apartment};
use bevy_hosig::scene::gltf_load::load_gltf;
use bevy_hosig::scene::points::{PointCloudConfig, ScenePoints, sample_scene};
use bevy_hosig::scene::sdf::SceneSdf;
use bevy_hosig::scene::shapes::cuboid;
use bevy_hosig::scene::{TriangleScene, is_evaluation_seed};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn temp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hosig-nav-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

struct Level {
    apartment: Apartment,
    scene: TriangleScene,
    points: ScenePoints,
    map: ObstacleMap,
}

fn level(seed: u64) -> Level {
    let apartment = generate_apartment(seed, &ApartmentConfig::default()).unwrap();
    let scene = apartment.to_scene().unwrap();
    let points = sample_scene(&scene, &PointCloudConfig { seed, ..Default::default() }).unwrap();
    let map = ObstacleMap::from_scene_points(&points, MapConfig::default()).unwrap();
    Level { apartment, scene, points, map }
}

/// Asserts that no waypoint and no straight piece of a route enters a raw-occupied cell.
fn assert_clear(map: &ObstacleMap, route: &Route) {
    let pts = route.floor_points();
    let cs = map.cell_size();
    for p in &pts {
        let c = map.cell_of(*p).expect("waypoint on the map");
        assert!(map.is_free(c), "waypoint {p} in an obstacle cell {c:?}");
    }
    for s in pts.windows(2) {
        let (a, b) = (s[0], s[1]);
        let lo = map.cell_of_unchecked(a.min(b));
        let hi = map.cell_of_unchecked(a.max(b));
        for z in lo.z - 1..=hi.z + 1 {
            for x in lo.x - 1..=hi.x + 1 {
                let c = Cell::new(x, z);
                if map.contains_cell(c) && map.is_occupied(c) {
                    let min = map.origin() + Vec2::new(x as f32, z as f32) * cs;
                    let d = segment_box_distance(a, b, min, min + Vec2::splat(cs));
                    assert!(d > 0.0, "piece {a} -> {b} enters obstacle cell {c:?}");
                }
            }
        }
    }
}

#[test]
fn generated_apartments_are_deterministic_furnished_and_round_trip_through_glb() {
    let a = generate_apartment(7, &ApartmentConfig::default()).unwrap();
    let b = generate_apartment(7, &ApartmentConfig::default()).unwrap();
    assert_eq!(a, b, "same seed, same apartment");
    let glb = a.to_glb().unwrap();
    assert_eq!(glb, b.to_glb().unwrap());
    assert_ne!(a.metadata, generate_apartment(8, &ApartmentConfig::default()).unwrap().metadata);

    let m = &a.metadata;
    assert!(!m.evaluation && !is_evaluation_seed(7));
    assert!((4..=6).contains(&m.rooms.len()), "{} rooms", m.rooms.len());
    assert_eq!(m.doors.len(), m.rooms.len() - 1);
    for d in &m.doors {
        assert!((0.8..=1.0).contains(&d.width), "door {}", d.width);
    }
    for kind in ["bottle", "cup", "mouse"] {
        assert!(m.objects.iter().any(|o| o.kind == kind), "no {kind}");
    }
    let mut heights: Vec<i32> = m.surfaces.iter().map(|s| (s.height * 100.0).round() as i32).collect();
    heights.sort();
    heights.dedup();
    assert!(heights.len() >= 4, "surface heights {heights:?}");
    assert!(!m.chairs.is_empty());
    for c in &m.chairs {
        assert!((0.35..0.55).contains(&c.seat_height));
    }
    // Objects rest on their surfaces, inside them.
    for o in &m.objects {
        let s = m.surface(&o.surface).unwrap();
        assert!((o.position[1] - s.height).abs() < 1e-4);
        assert!(
            o.position[0] >= s.min[0]
                && o.position[0] <= s.max[0]
                && o.position[2] >= s.min[1]
                && o.position[2] <= s.max[1]
        );
    }
    // Free points in every room.
    for r in &m.rooms {
        assert!(m.free_point_rooms.contains(&r.id), "no free point in {} ({})", r.id, r.kind);
    }

    let path = temp("apartment7.glb");
    a.write_glb(&path).unwrap();
    let loaded = load_gltf(&path).unwrap();
    assert_eq!(loaded.metadata.as_ref(), Some(m), "metadata travels in the GLB");
    let direct = a.to_scene().unwrap();
    assert_eq!(loaded.triangle_count(), direct.triangle_count());
    let (lb, db) = (loaded.bounds(), direct.bounds());
    assert!((lb.min - db.min).length() < 1e-4 && (lb.max - db.max).length() < 1e-4);
    // Every object is its own movable node, where the metadata says.
    for o in &m.objects {
        let id = loaded.find_object(&o.node).unwrap_or_else(|| panic!("no node {}", o.node));
        let obj = loaded.object(id).unwrap();
        assert!(obj.movable && obj.label == o.kind);
        let b = loaded.object_bounds(id).unwrap();
        assert!((b.min.y - o.position[1]).abs() < 1e-3, "{} rests at {}", o.node, b.min.y);
    }
}

#[test]
fn the_point_cloud_sdf_and_map_agree_on_a_generated_scene() {
    let l = level(11);
    let sdf = SceneSdf::new(&l.scene).unwrap();
    let (closed, _) = sdf.piece_counts();
    assert!(closed > 50, "{closed} closed pieces");
    // The floor was found at the floor.
    assert!(l.map.floor().abs() < 0.01, "floor at {}", l.map.floor());
    // Interior points are inside, surface points are on the surface.
    for (i, p) in l.points.positions.iter().enumerate().step_by(997) {
        match l.points.kinds[i] {
            bevy_hosig::scene::points::PointKind::Interior => assert!(sdf.signed_distance(*p) < 0.0, "{p}"),
            bevy_hosig::scene::points::PointKind::Surface => assert!(sdf.distance(*p) < 1e-3, "{p}"),
        }
    }
    // A table top is an obstacle however few vertices it has; its middle is inside the solid top.
    let m = &l.apartment.metadata;
    let table = m.surfaces.iter().find(|s| s.furniture.contains("table") && s.height > 0.7).expect("a table");
    let c = (Vec2::from_array(table.min) + Vec2::from_array(table.max)) * 0.5;
    assert!(l.map.is_occupied(l.map.cell_of(c).unwrap()));
    assert!(sdf.is_inside(Vec3::new(c.x, table.height - 0.02, c.y)));
    assert!(!sdf.is_inside(Vec3::new(c.x, table.height + 0.3, c.y)) || m.objects.iter().any(|o| o.surface == table.id));
}

#[test]
fn routes_never_enter_obstacles_and_snapping_is_deterministic() {
    let l = level(21);
    let m = &l.apartment.metadata;
    let fp: Vec<Vec2> = m.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
    for neighbours in [Neighbours::Four, Neighbours::Eight] {
        let planner = PlannerConfig { neighbours, ..Default::default() };
        for (i, a) in fp.iter().enumerate() {
            let b = fp[(i * 7 + 3) % fp.len()];
            let route = plan_route(
                &l.map,
                &[KeyPoint { position: *a, height: None }, KeyPoint { position: b, height: None }],
                &planner,
                &PathConfig::default(),
            )
            .unwrap();
            assert_clear(&l.map, &route);
            assert!(route.min_clearance > 0.0);
            // Waypoints every 0.5 m of path at most (pieces may be shorter where a corner is split).
            for w in route.floor_points().windows(2) {
                assert!((w[1] - w[0]).length() <= 0.5 + 1e-3);
            }
            // Heights: the pelvis above the floor.
            for w in &route.waypoints {
                assert!((w.position.y - (l.map.floor() + PathConfig::default().pelvis_height)).abs() < 1e-5);
            }
        }
    }
    // A key point inside furniture snaps to the nearest free cell, the same one every time.
    let table = m.surfaces.iter().find(|s| s.height > 0.7 && s.furniture.contains("table")).unwrap();
    let inside = (Vec2::from_array(table.min) + Vec2::from_array(table.max)) * 0.5 + Vec2::new(0.013, -0.007);
    let planner = PlannerConfig { snap_radius: 3.0, ..Default::default() };
    let (p1, c1, d1) = snap_to_free(&l.map, inside, planner.snap_radius, 0).unwrap();
    for _ in 0..3 {
        assert_eq!(snap_to_free(&l.map, inside, planner.snap_radius, 0).unwrap(), (p1, c1, d1));
    }
    let (w, h) = l.map.size();
    for z in 0..h as i32 {
        for x in 0..w as i32 {
            let c = Cell::new(x, z);
            let roomy = l.map.region_of(c).is_some_and(|r| l.map.region_size(r) >= MIN_SNAP_REGION);
            if l.map.is_free(c) && roomy {
                assert!((l.map.center_of(c) - inside).length() >= d1 - 1e-6, "{c:?} is nearer than {c1:?}");
            }
        }
    }
    let route = plan_route(
        &l.map,
        &[KeyPoint { position: fp[0], height: None }, KeyPoint { position: inside, height: Some(0.46) }],
        &planner,
        &PathConfig::default(),
    )
    .unwrap();
    assert_eq!(route.snapped.len(), 1);
    assert_eq!(
        l.map.region_of(l.map.cell_of(route.snapped[0].to).unwrap()),
        l.map.region_of(l.map.cell_of(fp[0]).unwrap())
    );
    assert!(route.snapped[0].distance >= d1 - 1e-6);
    assert_clear(&l.map, &route);
    let last = route.waypoints.last().unwrap();
    assert_eq!(last.key_point, Some(1));
    assert!((last.position.y - (l.map.floor() + 0.46)).abs() < 1e-5, "interaction node height");
}

/// A floor with a closed room (four walls, no door) in the middle.
fn closed_room_scene() -> TriangleScene {
    let mut s = TriangleScene::new();
    let floor = cuboid(Vec3::new(0.0, -0.1, 0.0), Vec3::new(8.0, 0.0, 8.0));
    s.add_object("structure:floor", &floor.positions, &floor.triangles, Affine3A::IDENTITY).unwrap();
    for (min, max) in [
        (Vec3::new(3.0, 0.0, 3.0), Vec3::new(5.0, 2.5, 3.1)),
        (Vec3::new(3.0, 0.0, 4.9), Vec3::new(5.0, 2.5, 5.0)),
        (Vec3::new(3.0, 0.0, 3.0), Vec3::new(3.1, 2.5, 5.0)),
        (Vec3::new(4.9, 0.0, 3.0), Vec3::new(5.0, 2.5, 5.0)),
    ] {
        let w = cuboid(min, max);
        s.add_object("structure:wall", &w.positions, &w.triangles, Affine3A::IDENTITY).unwrap();
    }
    s
}

#[test]
fn a_closed_room_and_an_off_map_goal_are_typed_errors() {
    let scene = closed_room_scene();
    let points = sample_scene(&scene, &PointCloudConfig::default()).unwrap();
    let map = ObstacleMap::from_scene_points(&points, MapConfig::default()).unwrap();
    let keys = |a: Vec2, b: Vec2| [KeyPoint { position: a, height: None }, KeyPoint { position: b, height: None }];
    let err = plan_route(
        &map,
        &keys(Vec2::new(1.0, 1.0), Vec2::new(4.0, 4.0)),
        &PlannerConfig::default(),
        &PathConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(err, NavError::Unreachable { from: 0, to: 1, .. }), "{err}");
    assert!(err.to_string().contains("cannot be reached"));
    // The plain planner reports it too (it searches and runs out of cells).
    let err = plan_route(
        &map,
        &keys(Vec2::new(4.0, 4.0), Vec2::new(7.0, 7.0)),
        &PlannerConfig::plain(),
        &PathConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(err, NavError::Unreachable { .. }));
    let err = plan_route(
        &map,
        &keys(Vec2::new(1.0, 1.0), Vec2::new(40.0, 1.0)),
        &PlannerConfig::default(),
        &PathConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(err, NavError::OutsideMap { index: 1, .. }), "{err}");
    let err = plan_route(
        &map,
        &keys(Vec2::new(1.0, 1.0), Vec2::new(f32::NAN, 1.0)),
        &PlannerConfig::default(),
        &PathConfig::default(),
    )
    .unwrap_err();
    assert!(matches!(err, NavError::NonFinite(1)));
    assert!(matches!(
        plan_route(&map, &keys(Vec2::ONE, Vec2::ONE)[..1], &PlannerConfig::default(), &PathConfig::default()),
        Err(NavError::TooFewKeyPoints(1))
    ));
    // Inside the room, and outside it, routes work.
    let r = plan_route(
        &map,
        &keys(Vec2::new(1.0, 1.0), Vec2::new(7.0, 7.0)),
        &PlannerConfig::default(),
        &PathConfig::default(),
    )
    .unwrap();
    assert_clear(&map, &r);
    let r = plan_route(
        &map,
        &keys(Vec2::new(3.5, 3.5), Vec2::new(4.5, 4.5)),
        &PlannerConfig::default(),
        &PathConfig::default(),
    )
    .unwrap();
    assert_clear(&map, &r);
}

#[test]
fn moving_an_object_updates_the_map_locally_and_the_route_is_replanned() {
    let seed = 33;
    let apartment = generate_apartment(seed, &ApartmentConfig::default()).unwrap();
    let cloud = PointCloudConfig { seed, ..Default::default() };
    let mut nav = NavScene::new(apartment.to_scene().unwrap(), cloud, MapConfig::default()).unwrap();
    let original_raw = nav.map().raw_values().to_vec();
    let fp: Vec<Vec2> = apartment.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
    let keys = |a: Vec2, b: Vec2| [KeyPoint { position: a, height: None }, KeyPoint { position: b, height: None }];
    // The longest route between free points.
    let mut best: Option<(Route, Vec2)> = None;
    for a in &fp {
        for b in &fp {
            if let Ok(r) = nav.plan(&keys(*a, *b), &PlannerConfig::default(), &PathConfig::default())
                && best.as_ref().is_none_or(|(br, _)| r.length > br.length)
            {
                best = Some((r, *b));
            }
        }
    }
    let (route, goal) = best.unwrap();
    // Drop a cabinet-sized box onto the middle of the route, as a new object.
    let mid = route.floor_points()[route.waypoints.len() / 2];
    let block = cuboid(Vec3::new(-0.3, 0.0, -0.3), Vec3::new(0.3, 0.9, 0.3));
    let at = |p: Vec2| Affine3A::from_translation(Vec3::new(p.x, 0.0, p.y));
    let (id, stats) = nav.add_object("furniture:crate:new", &block.positions, &block.triangles, at(mid)).unwrap();
    assert!(stats.raw_cells > 10 && stats.raw_cells <= 7 * 7, "{stats:?}");
    assert!(stats.smoothed_cells <= 11 * 11, "only cells near the box are re-smoothed: {stats:?}");
    let rebuild = |nav: &NavScene| {
        let m = nav.map();
        let max = m.origin()
            + Vec2::new((m.size().0 - 1) as f32, (m.size().1 - 1) as f32) * m.cell_size()
            + Vec2::splat(0.05);
        let config =
            MapConfig { floor: FloorHeight::At(m.floor()), bounds: Some([m.origin(), max]), ..Default::default() };
        ObstacleMap::from_scene_points(nav.points(), config).unwrap()
    };
    let rebuilt = rebuild(&nav);
    assert_eq!(rebuilt.raw_values(), nav.map().raw_values(), "an incremental update equals a rebuild");
    for (a, b) in rebuilt.smoothed_values().iter().zip(nav.map().smoothed_values()) {
        assert!((a - b).abs() < 1e-3);
    }
    // Re-plan from where the character is now (a quarter of the way) to the same goal.
    let here = route.floor_points()[route.waypoints.len() / 4];
    let replanned =
        nav.replan_from(here, &keys(goal, goal)[..1], &PlannerConfig::default(), &PathConfig::default()).unwrap();
    assert_clear(nav.map(), &replanned);
    for p in replanned.floor_points() {
        assert!((p - mid).abs().max_element() > 0.3, "the new route avoids the box");
    }
    // Move it half a metre, then take it away: the map follows and ends as it began.
    let stats = nav.move_object(id, at(mid + Vec2::new(0.5, 0.0))).unwrap();
    assert!(stats.raw_cells <= 2 * 7 * 7 && stats.smoothed_cells <= 2 * 11 * 11, "{stats:?}");
    assert_eq!(rebuild(&nav).raw_values(), nav.map().raw_values());
    nav.remove_object(id).unwrap();
    assert_eq!(original_raw, nav.map().raw_values());
    assert!(nav.move_object(id, at(mid)).is_err(), "a removed object is gone");
}

#[test]
fn a_hundred_random_pairs_in_ten_evaluation_scenes() {
    let mut clearances = Vec::new();
    let mut lengths = 0.0;
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    for seed in 100_000..100_010u64 {
        let l = level(seed);
        assert!(l.apartment.metadata.evaluation);
        let map = &l.map;
        // Standing spots: cells at least 0.4 m from any obstacle (what a person would pick).
        let d = map.centre_distances();
        let spots: Vec<usize> = (0..d.len()).filter(|&i| (d[i] - 0.7072) * map.cell_size() >= 0.4).collect();
        assert!(spots.len() > 100, "seed {seed}");
        let (mut pairs, mut tries) = (0, 0);
        while pairs < 10 {
            tries += 1;
            assert!(tries < 500, "seed {seed}: too few reachable pairs");
            let a = map.center_of(map.cell_at(spots[rng.random_range(0..spots.len())]));
            let b = map.center_of(map.cell_at(spots[rng.random_range(0..spots.len())]));
            if (a - b).length() < 2.0 {
                continue;
            }
            let reachable = map.region_of(map.cell_of(a).unwrap()) == map.region_of(map.cell_of(b).unwrap());
            let result = plan_route(
                map,
                &[KeyPoint { position: a, height: None }, KeyPoint { position: b, height: None }],
                &PlannerConfig::default(),
                &PathConfig::default(),
            );
            match result {
                Ok(route) => {
                    assert!(reachable);
                    pairs += 1;
                    assert_clear(map, &route);
                    assert!((polyline_clearance(map, &route.floor_points(), 5.0) - route.min_clearance).abs() < 1e-6);
                    clearances.push(route.min_clearance);
                    lengths += route.length;
                }
                Err(e) => {
                    assert!(!reachable, "seed {seed}: {a} -> {b} is reachable but failed: {e}");
                    assert!(matches!(e, NavError::Unreachable { .. }));
                }
            }
        }
        // Arbitrary floor positions too: a path exactly when the (snapped) ends share a free region.
        let [min, max] = map.extent();
        for _ in 0..10 {
            let p = |rng: &mut ChaCha8Rng| {
                Vec2::new(rng.random_range(min.x + 0.3..max.x - 0.3), rng.random_range(min.y + 0.3..max.y - 0.3))
            };
            let (a, b) = (p(&mut rng), p(&mut rng));
            let planner = PlannerConfig::default();
            let Ok((_, ca, _)) = snap_to_free(map, a, planner.snap_radius, 0) else { continue };
            let Ok((_, cb, _)) = snap_to_free_in(map, b, planner.snap_radius, 1, map.region_of(ca)) else { continue };
            let reachable = map.region_of(ca) == map.region_of(cb);
            let result = plan_route(
                map,
                &[KeyPoint { position: a, height: None }, KeyPoint { position: b, height: None }],
                &planner,
                &PathConfig::default(),
            );
            assert_eq!(result.is_ok(), reachable, "seed {seed}: {a} -> {b}: {result:?}");
            if let Ok(route) = result {
                assert_clear(map, &route);
            }
        }
    }
    assert_eq!(clearances.len(), 100, "every reachable pair got a path");
    clearances.sort_by(f32::total_cmp);
    let median = 0.5 * (clearances[49] + clearances[50]);
    eprintln!(
        "100 pairs: median min clearance {median:.3} m, min {:.3} m, mean length {:.2} m",
        clearances[0],
        lengths / 100.0
    );
    assert!(median >= 0.25, "median minimum clearance {median}");
}

#[test]
fn the_coarse_pass_goes_through_its_key_cells_and_saves_expansions() {
    // The map alone drives the coarse pass: build it from the triangles, no scene metadata.
    let apartment = generate_apartment(100_004, &ApartmentConfig::default()).unwrap();
    let mut scene = TriangleScene::new();
    let source = apartment.to_scene().unwrap();
    for id in source.object_ids() {
        let o = source.object(id).unwrap();
        let r = o.vertex_range();
        let tris: Vec<[u32; 3]> =
            source.triangles()[o.triangle_range()].iter().map(|t| t.map(|i| i - r.start as u32)).collect();
        scene.add_object(&o.name, &source.positions()[r], &tris, Affine3A::IDENTITY).unwrap();
    }
    let points = sample_scene(&scene, &PointCloudConfig { seed: 4, ..Default::default() }).unwrap();
    let map = ObstacleMap::from_scene_points(&points, MapConfig::default()).unwrap();
    let fp: Vec<Vec2> = apartment.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect();
    let flat = PlannerConfig { coarse: false, ..Default::default() };
    let (mut with, mut without, mut keyed) = (0, 0, 0);
    let (mut clear_with, mut clear_without) = (Vec::new(), Vec::new());
    for (i, a) in fp.iter().enumerate() {
        for b in fp.iter().skip(i + 1) {
            let keys = [KeyPoint { position: *a, height: None }, KeyPoint { position: *b, height: None }];
            let route = plan_route(&map, &keys, &PlannerConfig::default(), &PathConfig::default()).unwrap();
            let plain = plan_route(&map, &keys, &flat, &PathConfig::default()).unwrap();
            assert_clear(&map, &route);
            let (ca, cb) = (map.cell_of(*a).unwrap(), map.cell_of(*b).unwrap());
            let cells = bevy_hosig::nav::astar::plan_cells(&map, ca, cb, &PlannerConfig::default()).unwrap().unwrap();
            assert_eq!(cells.cells, route.cells);
            // A 4-connected path of free cells through every key cell, in order.
            assert_eq!((cells.cells[0], *cells.cells.last().unwrap()), (ca, cb));
            for pair in cells.cells.windows(2) {
                assert_eq!((pair[0].x - pair[1].x).abs() + (pair[0].z - pair[1].z).abs(), 1);
                assert!(map.is_free(pair[1]));
            }
            let mut at = 0;
            for v in &cells.via {
                at += cells.cells[at..].iter().position(|c| c == v).expect("the path passes the key cell") + 1;
            }
            keyed += usize::from(!cells.via.is_empty());
            with += route.expanded;
            without += plain.expanded;
            clear_with.push(route.min_clearance);
            clear_without.push(plain.min_clearance);
        }
    }
    assert!(keyed > 10, "{keyed} routes needed key cells");
    assert!(with * 2 < without, "expanded {with} with the coarse pass, {without} without");
    clear_with.sort_by(f32::total_cmp);
    clear_without.sort_by(f32::total_cmp);
    let (mw, mo) = (clear_with[clear_with.len() / 2], clear_without[clear_without.len() / 2]);
    eprintln!("coarse pass: expanded {with} vs {without}, median min clearance {mw:.3} vs {mo:.3} m");
    assert!(mw >= 0.9 * mo, "median min clearance {mw} with the coarse pass, {mo} without");
}

fn hosig() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hosig"))
}

#[test]
fn the_command_line_contract() {
    let glb = temp("cli_scene.glb");
    let png = temp("cli_route.png");
    let out = hosig().args(["make-scene", "--seed", "5", "--out", glb.to_str().unwrap(), "--json"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["bounds"]["min"].as_array().unwrap().len(), 3);
    assert_eq!(v["bounds"]["max"].as_array().unwrap().len(), 3);
    let free = v["free_points"].as_array().unwrap();
    assert!(free.len() >= 8 && free[0].as_array().unwrap().len() == 2);
    let s = &v["surfaces"][0];
    assert!(
        s["id"].is_string()
            && s["height"].is_number()
            && s["min"].as_array().unwrap().len() == 2
            && s["max"].as_array().unwrap().len() == 2
    );
    let c = &v["chairs"][0];
    assert!(
        c["id"].is_string()
            && c["seat_height"].is_number()
            && c["position"].as_array().unwrap().len() == 3
            && c["facing_deg"].is_number()
    );
    let o = &v["objects"][0];
    assert!(
        o["id"].is_string()
            && o["kind"].is_string()
            && o["position"].as_array().unwrap().len() == 3
            && o["yaw_deg"].is_number()
    );

    let xz = |p: &serde_json::Value| format!("{},{}", p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
    let (from, via, to) = (xz(&free[0]), xz(&free[free.len() / 2]), xz(&free[free.len() - 1]));
    let out = hosig()
        .args([
            "nav",
            "--scene",
            glb.to_str().unwrap(),
            "--from",
            &from,
            "--via",
            &via,
            "--to",
            &to,
            "--png",
            png.to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let wps = r["waypoints"].as_array().unwrap();
    assert!(wps.len() >= 2 && wps[0].as_array().unwrap().len() == 3);
    for key in ["length_m", "plan_ms", "expanded", "min_clearance_m"] {
        assert!(r[key].is_number(), "{key}");
    }
    assert!(r["snapped"].is_array());
    assert!(r["min_clearance_m"].as_f64().unwrap() > 0.0);
    let img = image::open(&png).unwrap();
    assert!(img.width() > 100 && img.height() > 100);

    // Off the map: one line saying which key point and why, non-zero exit.
    let out = hosig()
        .args(["nav", "--scene", glb.to_str().unwrap(), "--from", &from, "--to", "500,-3", "--json"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("key point 1") && err.contains("outside the map"), "{err}");
    for sub in ["make-scene", "nav"] {
        let out = hosig().args([sub, "--help"]).output().unwrap();
        assert!(out.status.success() && String::from_utf8_lossy(&out.stdout).contains("Usage"));
    }
}

#[test]
fn an_unreachable_goal_on_the_command_line_exits_non_zero() {
    // A closed room written as a GLB through the generator's writer is not possible, so write one.
    let scene = closed_room_scene();
    let mut b = bevy_hosig::gltf_write::GlbBuilder::new();
    let mut nodes = Vec::new();
    for id in scene.object_ids() {
        let o = scene.object(id).unwrap();
        let r = o.vertex_range();
        let pos = b.add_vec3s(&scene.positions()[r.clone()]);
        let tris: Vec<u32> =
            scene.triangles()[o.triangle_range()].iter().flatten().map(|i| i - r.start as u32).collect();
        let ind = b.add_u32_indices(&tris);
        let mesh = b.add_mesh(o.name.clone(), vec![bevy_hosig::gltf_write::Primitive::new(pos).with_indices(ind)]);
        nodes.push(b.add_node(bevy_hosig::gltf_write::Node::named(o.name.clone()).with_mesh(mesh)));
    }
    b.set_scene_roots(nodes);
    let glb = temp("closed_room.glb");
    b.write(&glb).unwrap();
    let out = hosig()
        .args(["nav", "--scene", glb.to_str().unwrap(), "--from", "1,1", "--to", "4,4", "--json"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("cannot be reached") && err.contains("key point 1"), "{err}");
}

/// Calibration sweep (not part of the suite): the 100-pair evaluation for several point weights,
/// kernels and planners. `HOSIG_WEIGHTS=1,10 HOSIG_KERNELS=5,7 cargo test --test navigation -- --ignored sweep --nocapture`
#[test]
#[ignore]
fn sweep() {
    let list = |name: &str, default: &str| -> Vec<f32> {
        std::env::var(name).unwrap_or(default.to_string()).split(',').map(|v| v.parse().unwrap()).collect()
    };
    let weights = list("HOSIG_WEIGHTS", "1,10");
    let kernels = list("HOSIG_KERNELS", "5");
    let lengths = list("HOSIG_LENGTH", "1");
    let relax_iterations = list("HOSIG_RELAX", "30");
    let levels: Vec<(u64, ScenePoints)> = (100_000..100_010u64)
        .map(|seed| {
            let a = generate_apartment(seed, &ApartmentConfig::default()).unwrap();
            (seed, sample_scene(&a.to_scene().unwrap(), &PointCloudConfig { seed, ..Default::default() }).unwrap())
        })
        .collect();
    for &k in &kernels {
        for &w in &weights {
            for (&lc, &ri) in lengths.iter().flat_map(|l| relax_iterations.iter().map(move |r| (l, r))) {
                let path_config = PathConfig { relax_iterations: ri as usize, ..Default::default() };
                let planners = [
                    ("hosig4", PlannerConfig { length_cost: lc, ..Default::default() }),
                    ("hosig4-flat", PlannerConfig { length_cost: lc, coarse: false, ..Default::default() }),
                    ("hosig8", PlannerConfig { neighbours: Neighbours::Eight, length_cost: lc, ..Default::default() }),
                    ("plain4", PlannerConfig::plain()),
                ];
                for (name, planner) in planners {
                    let mut rng = ChaCha8Rng::seed_from_u64(2024);
                    let (mut clear, mut len, mut exp, mut ms) = (Vec::new(), 0.0, Vec::new(), 0.0);
                    let mut raw_clear = Vec::new();
                    for (_, points) in &levels {
                        let config = MapConfig { point_weight: w, smoothing: k as usize, ..Default::default() };
                        let map = ObstacleMap::from_scene_points(points, config).unwrap();
                        let d = map.centre_distances();
                        let spots: Vec<usize> =
                            (0..d.len()).filter(|&i| (d[i] - 0.7072) * map.cell_size() >= 0.4).collect();
                        let mut pairs = 0;
                        while pairs < 10 {
                            let a = map.center_of(map.cell_at(spots[rng.random_range(0..spots.len())]));
                            let b = map.center_of(map.cell_at(spots[rng.random_range(0..spots.len())]));
                            if (a - b).length() < 2.0 {
                                continue;
                            }
                            let t = std::time::Instant::now();
                            if let Ok(r) = plan_route(
                                &map,
                                &[KeyPoint { position: a, height: None }, KeyPoint { position: b, height: None }],
                                &planner,
                                &path_config,
                            ) {
                                ms += t.elapsed().as_secs_f64() * 1e3;
                                pairs += 1;
                                clear.push(r.min_clearance);
                                let centres: Vec<Vec2> = r.cells.iter().map(|c| map.center_of(*c)).collect();
                                raw_clear.push(polyline_clearance(&map, &centres, 5.0));
                                len += r.length;
                                exp.push(r.expanded);
                            }
                        }
                    }
                    clear.sort_by(f32::total_cmp);
                    raw_clear.sort_by(f32::total_cmp);
                    exp.sort();
                    eprintln!(
                        "k {k} w {w:4} len {lc} relax {ri} {name}: clearance median {:.3} p25 {:.3} p10 {:.3} (cells {:.3}) | length {:.2} m | expanded median {} mean {} | {:.3} ms",
                        0.5 * (clear[49] + clear[50]),
                        clear[25],
                        clear[10],
                        0.5 * (raw_clear[49] + raw_clear[50]),
                        len / 100.0,
                        exp[50],
                        exp.iter().sum::<usize>() / 100,
                        ms / 100.0
                    );
                }
            }
        }
    }
}
