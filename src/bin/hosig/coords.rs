//! Command-line coordinates: `X,Z` floor points, `X,Y,Z` world points, `X,Z;X,Z;...` polylines.
//! One parser for every command, so they accept and reject the same text.

use bevy::math::{Vec2, Vec3};

/// `N` finite comma-separated numbers; `what` names the form in errors (`X,Z`, `X,Y,Z`).
fn numbers<const N: usize>(s: &str, what: &str) -> Result<[f32; N], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not {what}"))?;
    let a: [f32; N] = v.try_into().map_err(|_| format!("'{s}' is not {N} numbers {what}"))?;
    if a.iter().all(|x| x.is_finite()) { Ok(a) } else { Err(format!("'{s}' is not {N} finite numbers {what}")) }
}

/// A floor point `X,Z`.
pub fn parse_xz(s: &str) -> Result<Vec2, String> {
    numbers::<2>(s, "X,Z").map(Vec2::from_array)
}

/// A world point `X,Y,Z`.
pub fn parse_xyz(s: &str) -> Result<Vec3, String> {
    numbers::<3>(s, "X,Y,Z").map(Vec3::from_array)
}

/// A floor polyline `X,Z;X,Z;...` of at least two points.
pub fn parse_waypoints(s: &str) -> Result<Vec<Vec2>, String> {
    let pts: Vec<Vec2> = s
        .split(';')
        .filter(|p| !p.trim().is_empty())
        .map(|p| parse_xz(p).map_err(|e| format!("waypoint {e}")))
        .collect::<Result<_, _>>()?;
    if pts.len() < 2 {
        return Err("--waypoints needs at least two points".into());
    }
    Ok(pts)
}
