//! The message definitions a Humble bag most often needs, built in: Humble's rosbag2 stores no
//! definitions in the bag (the `message_definitions` table arrived with Iron), so a reader must
//! bring them. Fields only, in ROS 2 `.msg` syntax (defaults and constants kept where they
//! belong to the layout's meaning); the field order and types are what decides the CDR layout,
//! and they are those of the ROS 2 Humble interfaces (builtin_interfaces, std_msgs,
//! geometry_msgs, sensor_msgs, nav_msgs).

/// `(pkg/Type, definition)`, sorted by name.
pub(crate) const BUILTIN: &[(&str, &str)] = &[
    ("builtin_interfaces/Duration", "int32 sec\nuint32 nanosec\n"),
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    ("geometry_msgs/Accel", "Vector3 linear\nVector3 angular\n"),
    (
        "geometry_msgs/AccelStamped",
        "std_msgs/Header header\nAccel accel\n",
    ),
    (
        "geometry_msgs/AccelWithCovariance",
        "Accel accel\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/AccelWithCovarianceStamped",
        "std_msgs/Header header\nAccelWithCovariance accel\n",
    ),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/PointStamped",
        "std_msgs/Header header\nPoint point\n",
    ),
    (
        "geometry_msgs/Pose",
        "Point position\nQuaternion orientation\n",
    ),
    (
        "geometry_msgs/PoseStamped",
        "std_msgs/Header header\nPose pose\n",
    ),
    (
        "geometry_msgs/PoseWithCovariance",
        "Pose pose\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/PoseWithCovarianceStamped",
        "std_msgs/Header header\nPoseWithCovariance pose\n",
    ),
    (
        "geometry_msgs/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    ),
    (
        "geometry_msgs/QuaternionStamped",
        "std_msgs/Header header\nQuaternion quaternion\n",
    ),
    ("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n"),
    (
        "geometry_msgs/TwistStamped",
        "std_msgs/Header header\nTwist twist\n",
    ),
    (
        "geometry_msgs/TwistWithCovariance",
        "Twist twist\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/TwistWithCovarianceStamped",
        "std_msgs/Header header\nTwistWithCovariance twist\n",
    ),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/Vector3Stamped",
        "std_msgs/Header header\nVector3 vector\n",
    ),
    ("geometry_msgs/Wrench", "Vector3 force\nVector3 torque\n"),
    (
        "geometry_msgs/WrenchStamped",
        "std_msgs/Header header\nWrench wrench\n",
    ),
    (
        "nav_msgs/Odometry",
        "std_msgs/Header header\nstring child_frame_id\n\
         geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    ),
    (
        "sensor_msgs/FluidPressure",
        "std_msgs/Header header\nfloat64 fluid_pressure\nfloat64 variance\n",
    ),
    (
        "sensor_msgs/Imu",
        "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n\
         float64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\n\
         float64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\n\
         float64[9] linear_acceleration_covariance\n",
    ),
    (
        "sensor_msgs/JointState",
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n\
         float64[] effort\n",
    ),
    (
        "sensor_msgs/MagneticField",
        "std_msgs/Header header\ngeometry_msgs/Vector3 magnetic_field\n\
         float64[9] magnetic_field_covariance\n",
    ),
    (
        "sensor_msgs/NavSatFix",
        "std_msgs/Header header\nNavSatStatus status\nfloat64 latitude\nfloat64 longitude\n\
         float64 altitude\nfloat64[9] position_covariance\n\
         uint8 COVARIANCE_TYPE_UNKNOWN=0\nuint8 COVARIANCE_TYPE_APPROXIMATED=1\n\
         uint8 COVARIANCE_TYPE_DIAGONAL_KNOWN=2\nuint8 COVARIANCE_TYPE_KNOWN=3\n\
         uint8 position_covariance_type\n",
    ),
    (
        "sensor_msgs/NavSatStatus",
        "int8 STATUS_NO_FIX=-1\nint8 STATUS_FIX=0\nint8 STATUS_SBAS_FIX=1\n\
         int8 STATUS_GBAS_FIX=2\nint8 status\nuint16 SERVICE_GPS=1\nuint16 SERVICE_GLONASS=2\n\
         uint16 SERVICE_COMPASS=4\nuint16 SERVICE_GALILEO=8\nuint16 service\n",
    ),
    (
        "sensor_msgs/RelativeHumidity",
        "std_msgs/Header header\nfloat64 relative_humidity\nfloat64 variance\n",
    ),
    (
        "sensor_msgs/Temperature",
        "std_msgs/Header header\nfloat64 temperature\nfloat64 variance\n",
    ),
    ("std_msgs/Bool", "bool data\n"),
    ("std_msgs/Byte", "byte data\n"),
    ("std_msgs/Char", "char data\n"),
    (
        "std_msgs/ColorRGBA",
        "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    ),
    ("std_msgs/Empty", ""),
    ("std_msgs/Float32", "float32 data\n"),
    (
        "std_msgs/Float32MultiArray",
        "MultiArrayLayout layout\nfloat32[] data\n",
    ),
    ("std_msgs/Float64", "float64 data\n"),
    (
        "std_msgs/Float64MultiArray",
        "MultiArrayLayout layout\nfloat64[] data\n",
    ),
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
    ),
    ("std_msgs/Int16", "int16 data\n"),
    ("std_msgs/Int32", "int32 data\n"),
    (
        "std_msgs/Int32MultiArray",
        "MultiArrayLayout layout\nint32[] data\n",
    ),
    ("std_msgs/Int64", "int64 data\n"),
    ("std_msgs/Int8", "int8 data\n"),
    (
        "std_msgs/MultiArrayDimension",
        "string label\nuint32 size\nuint32 stride\n",
    ),
    (
        "std_msgs/MultiArrayLayout",
        "MultiArrayDimension[] dim\nuint32 data_offset\n",
    ),
    ("std_msgs/String", "string data\n"),
    ("std_msgs/UInt16", "uint16 data\n"),
    ("std_msgs/UInt32", "uint32 data\n"),
    ("std_msgs/UInt64", "uint64 data\n"),
    ("std_msgs/UInt8", "uint8 data\n"),
];

/// The built-in definition of `pkg/Type`.
pub(crate) fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN
        .binary_search_by(|(n, _)| n.cmp(&name))
        .ok()
        .map(|i| BUILTIN[i].1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table_is_sorted_and_unique() {
        assert!(
            BUILTIN.windows(2).all(|w| w[0].0 < w[1].0),
            "sort BUILTIN by name"
        );
        assert_eq!(
            builtin("sensor_msgs/Imu").map(|t| t.lines().count()),
            Some(7)
        );
        assert!(
            builtin("sensor_msgs/msg/Imu").is_none(),
            "names are pkg/Type"
        );
    }
}
