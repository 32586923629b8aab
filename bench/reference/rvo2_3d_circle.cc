// The orca-rvo2-3d benchmark's driver for RVO2-3D (compiled against the RVO2-3D v1.1 sources that
// bench/benchmarks/orca_rvo2_3d.py is given; they are not part of this repository). The 3D circle
// swap of bench/benchmarks/orca_circle.py: N agents, each flying to its goal; the preferred
// velocity points at the goal at v_max, slowing to land on it within one step. Only
// RVOSimulator::doStep is timed.
// Usage: rvo2_3d_circle N STEPS < state  (state: N lines "x y z gx gy gz", start and goal [m])
//   ->  prints "wall_s cpu_s agent_steps" and then the N final positions "x y z".
// The start and goal state come from stdin so that both sides fly the same random altitudes.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <vector>

#include "RVOSimulator.h"
#include "Vector3.h"

int main(int argc, char **argv) {
  const int n = argc > 1 ? std::atoi(argv[1]) : 1000;
  const int steps = argc > 2 ? std::atoi(argv[2]) : 1500;
  const float dt = 1.0f, detection = 200.0f, horizon = 5.0f, radius = 50.0f, vmax = 20.0f;
  RVO::RVOSimulator sim(dt, detection, 32, horizon, radius, vmax);
  std::vector<RVO::Vector3> goals;
  for (int i = 0; i < n; ++i) {
    double x, y, z, gx, gy, gz;
    if (std::scanf("%lf %lf %lf %lf %lf %lf", &x, &y, &z, &gx, &gy, &gz) != 6) {
      std::fprintf(stderr, "rvo2_3d_circle: expected %d state lines on stdin, got %d\n", n, i);
      return 1;
    }
    sim.addAgent(RVO::Vector3(static_cast<float>(x), static_cast<float>(y),
                              static_cast<float>(z)));
    goals.push_back(RVO::Vector3(static_cast<float>(gx), static_cast<float>(gy),
                                 static_cast<float>(gz)));
  }
  double wall_s = 0.0, cpu_s = 0.0;
  for (int k = 0; k < steps; ++k) {
    for (int i = 0; i < n; ++i) {
      const RVO::Vector3 to_goal = goals[i] - sim.getAgentPosition(i);
      const float dist = RVO::abs(to_goal);
      const float speed = std::fmin(vmax, dist / dt);
      sim.setAgentPrefVelocity(i, dist > 0.0f ? to_goal / dist * speed : RVO::Vector3());
    }
    const std::clock_t c0 = std::clock();
    const auto t0 = std::chrono::steady_clock::now();
    sim.doStep();
    wall_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    cpu_s += static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  }
  std::printf("%.9f %.9f %lld\n", wall_s, cpu_s, static_cast<long long>(n) * steps);
  for (int i = 0; i < n; ++i) {
    const RVO::Vector3 &p = sim.getAgentPosition(i);
    std::printf("%.6f %.6f %.6f\n", p.x(), p.y(), p.z());
  }
  return 0;
}
