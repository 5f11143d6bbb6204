//! The three messages `--ros2` publishes, in the encoding ROS 2 puts on the wire: CDR (XCDR1,
//! little-endian, as Fast-CDR writes it for rmw_zenoh), a 4-byte encapsulation header
//! `00 01 00 00` and then the fields, each aligned to its size counted from the end of that
//! header; a string is its length with the NUL, its bytes and the NUL; a sequence its count
//! and its elements.

/// A stamp (`builtin_interfaces/msg/Time`): seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// `ns` nanoseconds from 0.
    pub fn of_ns(ns: u64) -> Self {
        Self {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// A place and a heading in the plane, as a 3D pose: (x, y, 0) and a rotation about z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarPose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl PlanarPose {
    /// The rotation by θ about z as a quaternion (x, y, z, w).
    fn quaternion(&self) -> [f64; 4] {
        let (s, c) = (self.theta / 2.0).sin_cos();
        [0.0, 0.0, s, c]
    }
}

/// A CDR buffer being written.
struct Writer(Vec<u8>);

impl Writer {
    fn new() -> Self {
        // CDR_LE, options 0
        Self(vec![0x00, 0x01, 0x00, 0x00])
    }

    /// Pads to a multiple of `n` bytes after the encapsulation header.
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }

    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn i32(&mut self, v: i32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn f64(&mut self, v: f64) {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
    }

    fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }

    fn time(&mut self, t: Time) {
        self.i32(t.sec);
        self.u32(t.nanosec);
    }

    /// `std_msgs/msg/Header`.
    fn header(&mut self, t: Time, frame_id: &str) {
        self.time(t);
        self.string(frame_id);
    }

    /// A position (x, y, 0) and the orientation, as `geometry_msgs` Point/Vector3 and Quaternion.
    fn pose(&mut self, p: &PlanarPose) {
        for v in [p.x, p.y, 0.0].into_iter().chain(p.quaternion()) {
            self.f64(v);
        }
    }
}

/// `geometry_msgs/msg/PoseStamped`.
pub fn pose_stamped(t: Time, frame_id: &str, p: &PlanarPose) -> Vec<u8> {
    let mut w = Writer::new();
    w.header(t, frame_id);
    w.pose(p);
    w.0
}

/// `tf2_msgs/msg/TFMessage`: one `geometry_msgs/msg/TransformStamped` per (child frame, pose),
/// each a child of `parent`.
pub fn tf_message<'a>(
    t: Time,
    parent: &str,
    frames: impl ExactSizeIterator<Item = (&'a str, PlanarPose)>,
) -> Vec<u8> {
    let mut w = Writer::new();
    w.u32(frames.len() as u32);
    for (child, p) in frames {
        w.header(t, parent);
        w.string(child);
        w.pose(&p);
    }
    w.0
}

/// `rosgraph_msgs/msg/Clock`.
pub fn clock(t: Time) -> Vec<u8> {
    let mut w = Writer::new();
    w.time(t);
    w.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        let s: String = s.split_whitespace().collect();
        (0..s.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
            .collect()
    }

    const STAMP: Time = Time {
        sec: 1_700_000_000,
        nanosec: 500,
    };

    // The bytes below are what rclpy's serialize_message (Fast-CDR, ros-rclpy 9.1.2,
    // ros-geometry-msgs 5.5.1) and cyclone's IDL (ros2_pyterfaces 0.3.0) write for the same
    // messages: checked again, live, by tests/py/ros2_check.py.

    #[test]
    fn a_pose_stamped_is_header_then_seven_doubles_from_an_8_byte_boundary() {
        let p = PlanarPose {
            x: 1.5,
            y: -2.0,
            theta: 0.0,
        };
        // "map\0" ends 16 bytes after the header: no padding before the doubles
        assert_eq!(
            pose_stamped(STAMP, "map", &p),
            hex("00010000 00f15365 f4010000 04000000 6d617000
                 000000000000f83f 00000000000000c0 0000000000000000
                 0000000000000000 0000000000000000 0000000000000000 000000000000f03f")
        );
        // "odom\0" ends at 17: 7 bytes of padding
        let b = pose_stamped(STAMP, "odom", &p);
        assert_eq!(b.len(), 84);
        assert_eq!(&b[16..28], &hex("6f646f6d 00000000 00000000")[..]);
        // a heading θ is the rotation θ about z: (0, 0, sin θ/2, cos θ/2)
        let q = PlanarPose {
            theta: std::f64::consts::FRAC_PI_2,
            ..p
        }
        .quaternion();
        assert_eq!(q[..2], [0.0, 0.0]);
        assert!((q[2] - 0.5f64.sqrt()).abs() < 1e-15 && (q[3] - 0.5f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn a_tf_message_is_a_count_then_transforms_each_with_its_frames() {
        let p = PlanarPose {
            x: 1.5,
            y: -2.0,
            theta: 0.0,
        };
        let b = tf_message(STAMP, "map", [("RL", p)].into_iter());
        let want = hex(
            "00010000 01000000 00f15365 f4010000 04000000 6d617000 03000000 524c0000 00000000
             000000000000f83f 00000000000000c0 0000000000000000
             0000000000000000 0000000000000000 0000000000000000 000000000000f03f",
        );
        assert_eq!(b, want);
        assert_eq!(b.len(), 92);
        // the second transform starts right after the first's doubles (4-aligned there), its
        // doubles again from an 8-byte boundary: 4 + 88 + 88 bytes
        let two = tf_message(STAMP, "world", [("RL", p), ("RF1", p)].into_iter());
        assert_eq!(&two[4..8], &2u32.to_le_bytes());
        assert_eq!(two.len(), 180);
        assert_eq!(&two[4 + 112..4 + 116], b"RF1\0");
    }

    #[test]
    fn a_clock_is_seconds_and_nanoseconds() {
        assert_eq!(clock(STAMP), hex("00010000 00f15365 f4010000"));
        assert_eq!(
            Time::of_ns(12_340_000_000),
            Time {
                sec: 12,
                nanosec: 340_000_000
            }
        );
    }
}
