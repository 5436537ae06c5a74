<!-- The teleoperation recorder: episodes of color, aligned depth and the commanded velocity in DATA.
     roslaunch fusionnav record.launch out:=/data/lab environment:="lab corridor" cmd_vel_topic:=/teleop/cmd_vel
     Start and stop episodes with 'rosservice call /fusionnav_recorder/start' (or stop).
     Every setting left empty here takes fusionnav's default ('fusionnav ros record -h' lists them).
     The node's args are one $(eval): roslaunch takes no other text beside an $(eval) in an attribute. -->
<launch>
  <arg name="out" doc="dataset directory (created if new; an existing dataset gains episodes)"/>
  <arg name="environment" default="" doc="free text stored with each episode"/>
  <arg name="idle" default="false" doc="true: wait for a start call before recording"/>
  <arg name="node_name" default="fusionnav_recorder"/>
  <arg name="color_topic" default="" doc="sensor_msgs/Image or CompressedImage"/>
  <arg name="depth_topic" default="" doc="sensor_msgs/Image aligned to color"/>
  <arg name="cmd_vel_topic" default="" doc="geometry_msgs/Twist or TwistStamped: the labels"/>
  <arg name="command_topic" default="" doc="deprecated: use cmd_vel_topic"/>
  <arg name="max_command_age" default="" doc="a frame takes the latest command only if it is at most this old, s"/>

  <node pkg="fusionnav" type="fusionnav_recorder" name="$(arg node_name)" output="screen" required="true"
        args="$(eval ' '.join(repr(str(word)) for word in ['--out', out, '--environment', environment]
              + (['--idle'] if idle else [])
              + sum([[flag, value] for flag, value in [('--color-topic', color_topic), ('--depth-topic', depth_topic),
                    ('--cmd-vel-topic', cmd_vel_topic), ('--command-topic', command_topic),
                    ('--max-command-age', max_command_age)] if value != ''], [])))"/>
</launch>
