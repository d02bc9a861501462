//! Subcommands for scenes and navigation: `make-scene` and `nav`.

use crate::coords::parse_xz;
use std::path::{Path, PathBuf};
use std::time::Instant;

use bevy::math::Vec2;
use bevy_hosig::nav::render::{DEFAULT_SCALE, Overlay, write_png};
use bevy_hosig::nav::{KeyPoint, MapConfig, Neighbours, ObstacleMap, PathConfig, PlannerConfig, plan_route};
use bevy_hosig::procedural::{ApartmentConfig, generate_apartment};
use bevy_hosig::scene::gltf_load::load_gltf;
use bevy_hosig::scene::points::{PointCloudConfig, sample_scene};
use clap::Args;
use serde_json::json;

#[derive(Args)]
pub struct MakeSceneArgs {
    /// Generator seed; seeds from 100000 on are reserved for evaluation.
    #[arg(long)]
    seed: u64,
    /// Output GLB file.
    #[arg(long)]
    out: PathBuf,
    /// Outer size along X in metres (default: drawn from the seed, 9-15).
    #[arg(long)]
    width: Option<f32>,
    /// Outer size along Z in metres (default: drawn from the seed, 8-12).
    #[arg(long)]
    depth: Option<f32>,
    /// Number of rooms (default: drawn from the seed, 4-6).
    #[arg(long)]
    rooms: Option<usize>,
    /// Also render the navigation map with the free standing points to this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Print the scene's metadata as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct NavArgs {
    /// Scene file (any glTF/GLB; generated scenes carry their metadata).
    #[arg(long)]
    scene: PathBuf,
    /// Start position on the floor.
    #[arg(long, value_parser = parse_xz, allow_hyphen_values = true)]
    from: Vec2,
    /// Goal position on the floor.
    #[arg(long, value_parser = parse_xz, allow_hyphen_values = true)]
    to: Vec2,
    /// Key points to pass through on the way, in order (repeatable).
    #[arg(long, value_parser = parse_xz, allow_hyphen_values = true)]
    via: Vec<Vec2>,
    /// Render the heat map, obstacles, path and key points to this PNG.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Use 8 neighbours instead of the paper's 4.
    #[arg(long)]
    eight: bool,
    /// Plain A* (length cost, Euclidean heuristic) instead of the paper's heuristic.
    #[arg(long)]
    plain: bool,
    /// Metres of path between waypoints.
    #[arg(long, default_value_t = 0.5)]
    spacing: f32,
    /// Pelvis height above the floor (default: the canonical skeleton's).
    #[arg(long)]
    pelvis_height: Option<f32>,
    /// Print the route as JSON.
    #[arg(long)]
    json: bool,
}

fn map_of(scene_path: &Path) -> Result<(ObstacleMap, usize, f64), String> {
    let t = Instant::now();
    let scene = load_gltf(scene_path).map_err(|e| e.to_string())?;
    let seed = scene.metadata.as_ref().map_or(0, |m| m.seed);
    let points = sample_scene(&scene, &PointCloudConfig { seed, ..Default::default() })
        .map_err(|e| format!("{}: {e}", scene_path.display()))?;
    let map = ObstacleMap::from_scene_points(&points, MapConfig::default())
        .map_err(|e| format!("{}: {e}", scene_path.display()))?;
    Ok((map, points.len(), t.elapsed().as_secs_f64() * 1e3))
}

pub fn make_scene(args: MakeSceneArgs) -> Result<(), String> {
    let config = ApartmentConfig { width: args.width, depth: args.depth, rooms: args.rooms, ..Default::default() };
    let apartment = generate_apartment(args.seed, &config).map_err(|e| format!("make-scene: {e}"))?;
    apartment.write_glb(&args.out).map_err(|e| format!("make-scene: {e}"))?;
    if let Some(png) = &args.png {
        let (map, _, _) = map_of(&args.out)?;
        let overlay = Overlay {
            key_points: apartment.metadata.free_points.iter().map(|p| Vec2::from_array(*p)).collect(),
            ..Default::default()
        };
        write_png(&map, &overlay, DEFAULT_SCALE, png).map_err(|e| format!("{}: {e}", png.display()))?;
    }
    let m = &apartment.metadata;
    if args.json {
        let mut v = m.to_json();
        v["glb"] = json!(args.out.display().to_string());
        println!("{v}");
    } else {
        println!(
            "{}: seed {}{}, {} rooms, {} doors, {} surfaces, {} seats, {} objects, {} free points",
            args.out.display(),
            m.seed,
            if m.evaluation { " (evaluation)" } else { "" },
            m.rooms.len(),
            m.doors.len(),
            m.surfaces.len(),
            m.chairs.len(),
            m.objects.len(),
            m.free_points.len()
        );
    }
    Ok(())
}

pub fn nav(args: NavArgs) -> Result<(), String> {
    let (map, point_count, map_ms) = map_of(&args.scene)?;
    let mut key_points = vec![KeyPoint { position: args.from, height: None }];
    key_points.extend(args.via.iter().map(|p| KeyPoint { position: *p, height: None }));
    key_points.push(KeyPoint { position: args.to, height: None });
    let mut planner = if args.plain { PlannerConfig::plain() } else { PlannerConfig::default() };
    if args.eight {
        planner.neighbours = Neighbours::Eight;
    }
    let mut path = PathConfig { spacing: args.spacing, ..Default::default() };
    if let Some(h) = args.pelvis_height {
        path.pelvis_height = h;
    }
    // Warm the map's derived caches (free regions, distances) so plan_ms times the search itself.
    map.regions();
    map.centre_distances();
    let t = Instant::now();
    let route = plan_route(&map, &key_points, &planner, &path).map_err(|e| format!("nav: {e}"))?;
    let plan_ms = t.elapsed().as_secs_f64() * 1e3;
    if let Some(png) = &args.png {
        let overlay = Overlay {
            paths: vec![route.floor_points()],
            key_points: key_points
                .iter()
                .enumerate()
                .map(|(i, k)| route.snapped.iter().find(|s| s.index == i).map_or(k.position, |s| s.to))
                .collect(),
            marks: route.snapped.iter().map(|s| s.from).collect(),
        };
        write_png(&map, &overlay, DEFAULT_SCALE, png).map_err(|e| format!("{}: {e}", png.display()))?;
    }
    let round = |v: f32| (v as f64 * 1e4).round() / 1e4;
    if args.json {
        let v = json!({
            "waypoints": route.waypoints.iter().map(|w| [round(w.position.x), round(w.position.y), round(w.position.z)]).collect::<Vec<_>>(),
            "key_point_waypoints": route.waypoints.iter().enumerate().filter_map(|(i, w)| w.key_point.map(|k| [k, i])).collect::<Vec<_>>(),
            "length_m": round(route.length),
            "plan_ms": (plan_ms * 1e3).round() / 1e3,
            "expanded": route.expanded,
            "min_clearance_m": round(route.min_clearance),
            "snapped": route.snapped.iter().map(|s| json!({
                "index": s.index,
                "from": [round(s.from.x), round(s.from.y)],
                "to": [round(s.to.x), round(s.to.y)],
                "distance_m": round(s.distance),
            })).collect::<Vec<_>>(),
            "map": {
                "cells": [map.size().0, map.size().1],
                "cell_m": map.cell_size(),
                "floor_y": round(map.floor()),
                "points": point_count,
                "build_ms": (map_ms * 10.0).round() / 10.0,
            },
        });
        println!("{v}");
    } else {
        println!(
            "{} waypoints, {:.2} m, min clearance {:.2} m, {} nodes expanded, {:.2} ms{}",
            route.waypoints.len(),
            route.length,
            route.min_clearance,
            route.expanded,
            plan_ms,
            if route.snapped.is_empty() {
                String::new()
            } else {
                format!(", {} key point(s) snapped", route.snapped.len())
            }
        );
    }
    Ok(())
}
