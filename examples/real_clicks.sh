#!/bin/bash
# Drives `task_commands` with real X11 mouse clicks and key presses (xdotool) under xvfb-run and
# checks the whole input path, twice:
# 1. the example's own clicks: each click's cursor pixel, cast through the camera onto the floor,
#    must send the selected character (key 2 selects the second) to the floor point under that
#    pixel, and the character must get there;
# 2. the debug view's panel: a click on its "relocate" button, one on an object (its pixel found by
#    projecting the object's logged position), one on a table top; the selected character must
#    carry that object there.
# Needs xvfb-run, xdotool and python3 (apt-get install xvfb xauth xdotool mesa-vulkan-drivers
# libvulkan1).
#
#   cargo build --release --features viewer --example task_commands
#   examples/real_clicks.sh [OUT_DIR]          # screenshots and logs land in OUT_DIR (/tmp)
#   examples/real_clicks.sh --check [OUT_DIR]  # checks the logs of an earlier run again
# Every frame is rendered in software: a run takes several minutes.
set -euo pipefail
inside=false
if [ "${1:-}" = "--inside-xvfb" ]; then inside=true; shift; fi
out=${1:-/tmp}
here=$(cd "$(dirname "$0")" && pwd)
bin=${CARGO_TARGET_DIR:-$here/../target}/release/examples/task_commands
[ -x "$bin" ] || { echo "real_clicks: $bin is not built"; exit 2; }

# The example's camera, for projecting world points to pixels and pixels onto the floor: at
# (5.5, 8.8, -3.1) looking at (5.5, 0, 3.2), Bevy's default perspective (vertical field of view
# pi/4), a 960 x 540 window (every frame is rendered, in software: keep it small).
camera_py='
import math, re, sys
eye, centre, fov, (w, h) = (5.5, 8.8, -3.1), (5.5, 0.0, 3.2), math.pi / 4, (960, 540)
def sub(a, b): return [a[i] - b[i] for i in range(3)]
def dot(a, b): return sum(a[i] * b[i] for i in range(3))
def norm(a): l = math.sqrt(dot(a, a)); return [x / l for x in a]
def cross(a, b): return [a[1]*b[2]-a[2]*b[1], a[2]*b[0]-a[0]*b[2], a[0]*b[1]-a[1]*b[0]]
fwd = norm(sub(centre, eye)); right = norm(cross(fwd, [0, 1, 0])); up = cross(right, fwd)
t = math.tan(fov / 2)
def on_plane(px, py, height):
    x, y = (2 * px / w - 1) * t * w / h, (1 - 2 * py / h) * t
    d = [fwd[i] + right[i] * x + up[i] * y for i in range(3)]
    s = (height - eye[1]) / d[1]
    return eye[0] + d[0] * s, eye[2] + d[2] * s
def pixel(p):
    v = sub(p, eye); z = dot(v, fwd)
    return ((dot(v, right) / z / (t * w / h) + 1) * w / 2, (1 - dot(v, up) / z / t) * h / 2)
'

wait_for_window() {
  for _ in $(seq 1 120); do
    w=$(xdotool search --name "bevy_hosig task commands" 2>/dev/null | head -1 || true)
    [ -n "$w" ] && return 0
    sleep 1
  done
  echo "real_clicks: no window"; return 1
}

click() { xdotool mousemove "$1" "$2" && sleep 0.5 && xdotool click 1 && sleep 1.5; }

floor_clicks() {
  "$bin" --no-script --size 960x540 --screenshot-at done="$out/real_clicks.png" --frames 1500 > "$out/real_clicks.log" 2>&1 &
  local app=$!
  wait_for_window || { kill $app; exit 1; }
  sleep 5
  click 420 322                                      # npc 1 (selected at start)
  xdotool windowfocus "$w" 2>/dev/null || true       # no window manager: focus it for the keys
  xdotool key 2 && sleep 0.5                         # select npc 2
  click 570 248
  wait $app
}

panel_clicks() {
  local log="$out/real_clicks_panel.log"
  "$bin" --no-script --debug --size 960x540 --screenshot-at done="$out/real_clicks_panel.png" --frames 1500 > "$log" 2>&1 &
  local app=$!
  wait_for_window || { kill $app; exit 1; }
  sleep 5
  # An object in view, clear of the panel (left) and the help text (bottom right), and the centre
  # of the dining table nearest to it.
  read -r ox oy tx ty < <(python3 -c "$camera_py"'
log = open(sys.argv[1]).read()
objs = [(n, float(x), float(y), float(z)) for n, x, y, z in re.findall(r"object (\S+) at \(([-\d.]+), ([-\d.]+), ([-\d.]+)\)", log)]
tables = [(float(hh), float(x0), float(x1), float(z0), float(z1)) for f, hh, x0, x1, z0, z1 in
          re.findall(r"surface \S+ of (\S*dining_table\S*) at height ([-\d.]+), x ([-\d.]+)\.\.([-\d.]+), z ([-\d.]+)\.\.([-\d.]+)", log)]
seen = [(pixel([x, y + 0.06, z]), (x, z)) for n, x, y, z in objs]
seen = [(p, q) for p, q in seen if 360 < p[0] < 900 and 40 < p[1] < 400]
(opx, opy), (qx, qz) = seen[0]
hh, x0, x1, z0, z1 = min(tables, key=lambda s: math.hypot((s[1] + s[2]) / 2 - qx, (s[3] + s[4]) / 2 - qz))
tpx, tpy = pixel([(x0 + x1) / 2, hh, (z0 + z1) / 2])
print(round(opx), round(opy), round(tpx), round(tpy))
' "$log")
  echo "panel: object at pixel ($ox, $oy), table at pixel ($tx, $ty)" > "$out/real_clicks_panel.txt"
  click 122 130                                      # the panel's "relocate" click mode
  click "$ox" "$oy"                                  # pick the object
  click "$tx" "$ty"                                  # put it on the table
  wait $app
}

if $inside; then floor_clicks; panel_clicks; exit 0; fi
# `--check OUT_DIR` checks the logs of an earlier run again.
if [ "$out" != "--check" ]; then
  xvfb-run -a -s "-screen 0 960x540x24" "$0" --inside-xvfb "$out"
else
  out=${2:-/tmp}
fi

python3 -c "$camera_py"'
log = open(sys.argv[1]).read()
clicks = [tuple(map(float, m)) for m in re.findall(r"click at pixel \(([\d.]+), ([\d.]+)\)", log)]
sends = [(int(n), float(x), float(z)) for n, x, z in re.findall(r"npc (\d) sent to \(([-\d.]+), ([-\d.]+)\)", log)]
floor = float(re.search(r"floor at ([-\d.]+)", log).group(1)) if "floor at" in log else 0.0
done = {int(n): (float(x), float(z)) for n, x, z in
        re.findall(r"npc (\d): task \d+ completed, pelvis at \(([-\d.]+), ([-\d.]+)\)", log)}
ok = len(clicks) == 2 and len(sends) == 2
print(f"real_clicks: floor: {len(clicks)} clicks, {len(sends)} characters sent")
for (px, py), (npc, x, z), want in zip(clicks, sends, [1, 2]):
    ex, ez = on_plane(px, py, floor)
    err = math.hypot(x - ex, z - ez)
    end = done.get(npc)
    reach = math.hypot(end[0] - x, end[1] - z) if end else float("inf")
    print(f"  pixel ({px:.0f}, {py:.0f}): npc {npc} sent to ({x:.2f}, {z:.2f}), under the pixel ({ex:.2f}, {ez:.2f}), "
          f"off by {err:.3f} m; ended at {end}, {reach:.2f} m from the target")
    ok &= npc == want and err < 0.05 and reach < 0.3
panel = open(sys.argv[2]).read()
phases = re.findall(r"npc 1: task \d+ (Grasping|Carrying|Placing)", panel)
carried = re.search(r"npc 1: task \d+ completed", panel) is not None
where = re.search(r"panel: .*", open(sys.argv[3]).read())
label = where.group(0) if where else "panel: no clicks"
print(f"real_clicks: {label}; phases {phases}; completed {carried}")
ok &= carried and "Carrying" in phases and "Placing" in phases
print("real_clicks:", "ok" if ok else "FAILED")
sys.exit(0 if ok else 1)
' "$out/real_clicks.log" "$out/real_clicks_panel.log" "$out/real_clicks_panel.txt"
