"""Bailey's waypoint follower (``compute_steering`` of his simulators).

At every control step: if the current waypoint is within ``at_waypoint`` metres, switch to the next
one (after the last waypoint of the route, start the next loop, or stop after the last loop);
otherwise turn the steering towards the waypoint's bearing, by at most ``steer_rate * dt`` per step
and to at most ``max_steer``.
"""

from __future__ import annotations

import math

from .angles import wrap_angle


class WaypointFollower:
    def __init__(self, route, loops: int, max_steer: float, steer_rate: float, dt: float, at_waypoint: float):
        if loops < 1:
            raise ValueError("loops must be >= 1")
        self.route = route
        self.loops_left = int(loops)
        self.max_steer = float(max_steer)
        self.max_delta = float(steer_rate) * float(dt)
        self.at2 = float(at_waypoint) ** 2
        self.iwp = 0
        self.done = False

    def steer(self, pose, g: float) -> float:
        """New steering angle from the current pose and steering; sets ``done`` when the route ends."""
        wp = self.route[self.iwp]
        d2 = (wp[0] - pose[0]) ** 2 + (wp[1] - pose[1]) ** 2
        if d2 < self.at2:
            self.iwp += 1
            if self.iwp == len(self.route):
                self.loops_left -= 1
                if self.loops_left == 0:
                    self.done = True
                    return g
                self.iwp = 0
            wp = self.route[self.iwp]
        delta = wrap_angle(math.atan2(wp[1] - pose[1], wp[0] - pose[0]) - pose[2] - g)
        if abs(delta) > self.max_delta:
            delta = math.copysign(self.max_delta, delta)
        g += delta
        if abs(g) > self.max_steer:
            g = math.copysign(self.max_steer, g)
        return g
