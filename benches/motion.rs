//! Foundation hot paths: forward kinematics, feature encoding and retargeting, per frame.
//! `cargo bench --bench motion`

use bevy::math::{Quat, Vec3};
use bevy_hosig::motion::{ActionLabel, MotionClip, decode_positions, encode_clip};
use bevy_hosig::rig::{Retargeter, RigMap, RigSkeleton};
use bevy_hosig::skeleton::{JOINT_COUNT, PELVIS, Pose, Skeleton};
use criterion::{Criterion, criterion_group, criterion_main};

fn clip(frames: usize) -> MotionClip {
    let sk = Skeleton::canonical();
    let poses: Vec<Pose> = (0..frames)
        .map(|f| {
            let t = f as f32 / 30.0;
            let mut p = Pose::rest(&sk);
            p.root_translation = Vec3::new(t.sin(), 0.92, 1.2 * t);
            p.local_rotations[PELVIS] = Quat::from_rotation_y(0.3 * t);
            for j in 1..JOINT_COUNT {
                p.local_rotations[j] = Quat::from_rotation_x(0.3 * (t + j as f32).sin());
            }
            p
        })
        .collect();
    MotionClip::from_poses("bench", &poses, ActionLabel::Walk)
}

fn benches(c: &mut Criterion) {
    let sk = Skeleton::canonical();
    let clip = clip(300);
    let pose = clip.pose(100);
    c.bench_function("forward_kinematics_52_joints", |b| b.iter(|| sk.forward_kinematics(std::hint::black_box(&pose))));
    c.bench_function("encode_clip_300_frames", |b| b.iter(|| encode_clip(std::hint::black_box(&clip), &sk)));
    let features = encode_clip(&clip, &sk);
    c.bench_function("decode_positions_300_frames", |b| {
        b.iter(|| decode_positions(std::hint::black_box(&features), &sk))
    });
    let r = Retargeter::new(RigSkeleton::canonical(), &RigMap::humanoid()).unwrap();
    c.bench_function("retarget_pose", |b| b.iter(|| r.retarget(std::hint::black_box(&pose))));
}

criterion_group!(motion, benches);
criterion_main!(motion);
