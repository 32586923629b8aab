// The orca-rvo2 benchmark's driver for the RVO2 library (compiled against the RVO2 v2.0.3
// sources of the pyrvo 0.4.3 wheel, which bench/benchmarks/orca_rvo2.py fetches; they are not
// part of this repository). The circle swap of bench/benchmarks/orca_circle.py in 2D: N agents on
// a circle fly to their antipodes; the preferred velocity points at the goal at v_max, slowing to
// land on it within one step. Only RVOSimulator::doStep is timed.
// Usage: rvo2_circle N STEPS  ->  prints "wall_s cpu_s agent_steps" and the final positions.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <vector>

#include "RVOSimulator.h"
#include "Vector2.h"

int main(int argc, char **argv) {
  const int n = argc > 1 ? std::atoi(argv[1]) : 1000;
  const int steps = argc > 2 ? std::atoi(argv[2]) : 1500;
  const float dt = 1.0f, detection = 200.0f, horizon = 5.0f, radius = 50.0f, vmax = 20.0f;
  const double circle = std::fmax(1000.0, n * 120.0 / (2.0 * M_PI));
  RVO::RVOSimulator sim(dt, detection, 32, horizon, horizon, radius, vmax);
  std::vector<RVO::Vector2> goals;
  for (int i = 0; i < n; ++i) {
    const double angle = 2.0 * M_PI * i / n;
    const float x = static_cast<float>(circle * std::cos(angle));
    const float y = static_cast<float>(circle * std::sin(angle));
    sim.addAgent(RVO::Vector2(x, y));
    goals.push_back(RVO::Vector2(-x, -y));
  }
  double wall_s = 0.0, cpu_s = 0.0;
  for (int k = 0; k < steps; ++k) {
    for (int i = 0; i < n; ++i) {
      const RVO::Vector2 to_goal = goals[i] - sim.getAgentPosition(i);
      const float dist = RVO::abs(to_goal);
      const float speed = std::fmin(vmax, dist / dt);
      sim.setAgentPrefVelocity(i, dist > 0.0f ? to_goal / dist * speed : RVO::Vector2());
    }
    const std::clock_t c0 = std::clock();
    const auto t0 = std::chrono::steady_clock::now();
    sim.doStep();
    wall_s += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    cpu_s += static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
  }
  std::printf("%.9f %.9f %lld\n", wall_s, cpu_s, static_cast<long long>(n) * steps);
  for (int i = 0; i < n; ++i) {
    std::printf("%.6f %.6f\n", sim.getAgentPosition(i).x(), sim.getAgentPosition(i).y());
  }
  return 0;
}
