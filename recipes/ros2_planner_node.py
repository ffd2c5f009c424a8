"""ROS 2 node: a navidiff Planner between a people tracker, odometry, a goal and cmd_vel (docs/deploy.md).

    python recipes/ros2_planner_node.py --checkpoint outputs/navistar/seed0/policy.pt

Subscribes to people (geometry_msgs/PoseArray, or people_msgs/People with --people-type people),
odometry (nav_msgs/Odometry) and the goal (geometry_msgs/PoseStamped; a new goal resets the
Planner) and language commands (std_msgs/String on --command-topic, `Planner.command`: a goal and the
preference; a command that does not parse is logged and ignored); publishes geometry_msgs/Twist on
cmd_vel every time_step of the policy's config. People,
odometry and goal must share one fixed frame (the odometry frame; no tf lookup is done). Needs a
sourced ROS 2 install (rclpy); --help works without it.
"""
from __future__ import annotations

import argparse
import math


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] + " Running it needs rclpy (a sourced ROS 2 "
                                "install); --help does not.")
    p.add_argument("--checkpoint", required=True, help="policy.pt of a run, or a .pt2 export (Planner.export)")
    p.add_argument("--people-topic", default="/people", help="tracked people, in the odometry frame")
    p.add_argument("--people-type", choices=("pose_array", "people"), default="pose_array",
                   help="pose_array: geometry_msgs/PoseArray, positions only (velocities estimated here from "
                        "message stamps); people: people_msgs/People, positions, velocities and names as ids")
    p.add_argument("--odom-topic", default="/odom", help="nav_msgs/Odometry of the robot")
    p.add_argument("--goal-topic", default="/goal_pose", help="geometry_msgs/PoseStamped goal (RViz 2D Goal Pose)")
    p.add_argument("--cmd-vel-topic", default="/cmd_vel", help="geometry_msgs/Twist output, in the robot frame")
    p.add_argument("--command-topic", default="/navidiff/command",
                   help="std_msgs/String language commands (Planner.command: goal and preference; docs/language.md)")
    p.add_argument("--command", default=None, help="a language command to start with, e.g. 'keep 1 m from people'")
    p.add_argument("--rate", type=float, default=None, help="control rate in Hz (default: 1 / config time_step)")
    p.add_argument("--goal-tolerance", type=float, default=0.2, help="m: within this of the goal, publish zero")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    return p.parse_args(argv)


def _yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    try:
        import rclpy
        from geometry_msgs.msg import PoseArray, PoseStamped, Twist
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from std_msgs.msg import String
    except ImportError as e:
        raise SystemExit(f"ros2_planner_node needs rclpy and the ROS 2 message packages ({e}); source ROS 2 first")
    import numpy as np
    import torch

    from navidiff.deploy.planner import NearestNeighbourTracker, Planner

    torch.set_num_threads(args.threads)
    load = Planner.from_exported if args.checkpoint.endswith(".pt2") else Planner.from_checkpoint
    planner = load(args.checkpoint)
    time_step = planner.settings.time_step
    if args.command:
        planner.command(args.command)  # a parse error stops the node here, before anything moves

    class PlannerNode(Node):
        def __init__(self) -> None:
            super().__init__("navidiff_planner")
            self.people, self.odom, self.goal = np.zeros((0, 4)), None, planner.goal
            self.ids: list | None = None
            self.tracker, self.stamp = NearestNeighbourTracker(), None
            if args.people_type == "people":
                from people_msgs.msg import People
                self.create_subscription(People, args.people_topic, self.on_people, 10)
            else:
                self.create_subscription(PoseArray, args.people_topic, self.on_poses, 10)
            self.create_subscription(Odometry, args.odom_topic, self.on_odom, 10)
            self.create_subscription(PoseStamped, args.goal_topic, self.on_goal, 10)
            self.create_subscription(String, args.command_topic, self.on_command, 10)
            self.pub = self.create_publisher(Twist, args.cmd_vel_topic, 10)
            self.create_timer(1.0 / args.rate if args.rate else time_step, self.on_timer)

        def on_poses(self, msg) -> None:
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            pos = np.array([[p.position.x, p.position.y] for p in msg.poses]).reshape(-1, 2)
            dt = time_step if self.stamp is None or t <= self.stamp else t - self.stamp
            _, vel = self.tracker.update(pos, dt)  # at the tracker's rate, with its stamps
            self.people, self.ids, self.stamp = np.concatenate([pos, vel], 1), None, t

        def on_people(self, msg) -> None:
            self.people = np.array([[p.position.x, p.position.y, p.velocity.x, p.velocity.y]
                                    for p in msg.people]).reshape(-1, 4)
            self.ids = [p.name for p in msg.people] if all(p.name for p in msg.people) else None

        def on_odom(self, msg) -> None:
            pose, tw = msg.pose.pose, msg.twist.twist
            yaw = _yaw(pose.orientation)
            c, s = math.cos(yaw), math.sin(yaw)  # the twist is in the robot frame: rotate to the odometry frame
            vx, vy = c * tw.linear.x - s * tw.linear.y, s * tw.linear.x + c * tw.linear.y
            self.odom = (pose.position.x, pose.position.y, vx, vy, yaw)

        def on_goal(self, msg) -> None:
            self.goal = (msg.pose.position.x, msg.pose.position.y)
            planner.reset()  # a new goal is a new episode: fresh window and tracks
            self.get_logger().info(f"new goal {self.goal}")

        def on_command(self, msg) -> None:
            from navidiff.language import CommandError

            try:
                command = planner.command(msg.data)
            except CommandError as e:  # keep going with the previous goal and preference
                self.get_logger().warning(str(e))
                return
            if command.goal is not None and command.goal != self.goal:
                self.goal = planner.goal
                planner.reset()
            self.get_logger().info(f"command {msg.data!r}: goal {self.goal}, preference {planner.preference}")

        def on_timer(self) -> None:
            cmd = Twist()
            if self.odom is not None and self.goal is not None:
                px, py, vx, vy, yaw = self.odom
                if math.hypot(self.goal[0] - px, self.goal[1] - py) > args.goal_tolerance:
                    try:
                        a, b = planner.act({"px": px, "py": py, "vx": vx, "vy": vy, "theta": yaw}, self.people,
                                           self.goal, ids=self.ids)  # preference: the last command's
                    except ValueError as e:  # e.g. a non-finite detection: stop rather than publish NaN
                        self.get_logger().error(f"planner refused this step, publishing zero velocity: {e}")
                        self.pub.publish(cmd)
                        return
                    if planner.settings.kinematics == "unicycle":
                        cmd.linear.x, cmd.angular.z = a, b
                    else:  # world-frame (vx, vy) -> the robot frame of cmd_vel
                        c, s = math.cos(yaw), math.sin(yaw)
                        cmd.linear.x, cmd.linear.y = c * a + s * b, -s * a + c * b
            self.pub.publish(cmd)

    rclpy.init()
    node = PlannerNode()
    try:
        rclpy.spin(node)
    finally:
        node.pub.publish(Twist())  # stop the robot on the way out
        node.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
