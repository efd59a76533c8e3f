<launch>
  <!-- The physical rig: the ODrive (CANSimple 0.5 or 0.6, detected) on can0, the controller,
       a recorder. Bring can0 up first (README, "The CAN bridge and the real rig"). The bridge
       is a lifecycle node: this launch configures and activates it (launch_ros 0.26.12 or
       newer for <lifecycle_node>); nothing energises until
       ros2 service call /can_bridge/arm std_srvs/srv/Trigger   (/NS/can_bridge/arm with namespace:=NS)
       ros2 launch fdtsmc_ros rig.launch.xml [params:=...] [swing_up:=true] [bag_dir:=...] [namespace:=r1] [realtime:=false] [realtime_cpus:='']
       When the bridge or the controller exits, the whole launch shuts down.
       composed:=true (the default) runs the bridge and the controller in one rig_node process:
       the drive's count reply calls the law's tick and its torque frame goes out from the same
       call, with no DDS hop in the loop (docs/design/composed.md); the bridge then configures
       and activates itself (autostart), and ros2 lifecycle still drives it afterwards.
       composed:=false runs them as two processes over DDS. -->
  <arg name="params" default="$(find-pkg-share fdtsmc_ros)/config/rig.yaml"
       description="params file every node loads (fdtsmc identify / fdtsmc tune write one)"/>
  <arg name="record" default="true" description="record the run to an MCAP bag (true/false)"/>
  <arg name="bag_dir" default=""
       description="bag directory to create; empty: rosbag2_YYYY_MM_DD-HH_MM_SS in the working directory"/>
  <arg name="swing_up" default="false"
       description="true: swing up from hanging (overrides the params file); false: as the params file says"/>
  <arg name="namespace" default=""
       description="ROS namespace of every node, topic and service (two rigs: r1, r2); empty: the root"/>
  <arg name="realtime" default="true"
       description="bridge and controller SCHED_FIFO with memory locked where the host permits it (else a warning, normal scheduling); false: never ask"/>
  <arg name="realtime_cpus" default="1"
       description="with realtime, the CPUs the bridge (composed: the whole loop) is pinned to: '1' the second core, the first keeps DDS and the recorder; '' any CPU (docs/design/composed.md)"/>
  <arg name="composed" default="true"
       description="true: bridge and controller in one rig_node process, no DDS in the loop; false: two processes"/>
  <let name="bag_named" value="$(eval '&quot;$(var bag_dir)&quot; != &quot;&quot;')"/>
  <group if="$(var composed)">
    <!-- no name: the process holds two nodes (can_bridge, fdtsmc_controller), and a name
         would rename both -->
    <node pkg="fdtsmc_ros" exec="rig_node" namespace="$(var namespace)" output="screen"
          on_exit="shutdown" if="$(var swing_up)">
      <param from="$(var params)"/>
      <param name="realtime" value="$(var realtime)"/>
      <param name="realtime_cpus" value="'$(var realtime_cpus)'"/>
      <param name="autostart" value="true"/>
      <param name="swing_up" value="true"/>
    </node>
    <node pkg="fdtsmc_ros" exec="rig_node" namespace="$(var namespace)" output="screen"
          on_exit="shutdown" unless="$(var swing_up)">
      <param from="$(var params)"/>
      <param name="realtime" value="$(var realtime)"/>
      <param name="realtime_cpus" value="'$(var realtime_cpus)'"/>
      <param name="autostart" value="true"/>
    </node>
  </group>
  <group unless="$(var composed)">
    <lifecycle_node pkg="fdtsmc_ros" exec="can_bridge_node" name="can_bridge"
                    namespace="$(var namespace)" autostart="true" output="screen" on_exit="shutdown">
      <param from="$(var params)"/>
      <param name="realtime" value="$(var realtime)"/>
      <param name="realtime_cpus" value="'$(var realtime_cpus)'"/>
    </lifecycle_node>
    <node pkg="fdtsmc_ros" exec="controller_node" name="fdtsmc_controller"
          namespace="$(var namespace)" output="screen" on_exit="shutdown"
          if="$(var swing_up)">
      <param from="$(var params)"/>
      <param name="realtime" value="$(var realtime)"/>
      <param name="swing_up" value="true"/>
    </node>
    <node pkg="fdtsmc_ros" exec="controller_node" name="fdtsmc_controller"
          namespace="$(var namespace)" output="screen" on_exit="shutdown"
          unless="$(var swing_up)">
      <param from="$(var params)"/>
      <param name="realtime" value="$(var realtime)"/>
    </node>
  </group>
  <group if="$(var record)">
    <node pkg="fdtsmc_ros" exec="recorder_node" name="mcap_recorder"
          namespace="$(var namespace)" output="screen" if="$(var bag_named)">
      <param from="$(var params)"/>
      <param name="output" value="$(var bag_dir)"/>
    </node>
    <node pkg="fdtsmc_ros" exec="recorder_node" name="mcap_recorder"
          namespace="$(var namespace)" output="screen" unless="$(var bag_named)">
      <param from="$(var params)"/>
    </node>
  </group>
</launch>
