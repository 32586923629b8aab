"""What process faults cost a run, read from its recording: how long, and which steps.

The launcher knows when a process died, was restarted or was stopped (wall time). The recording
(stamped with wall time by the recorder) knows when each traffic step first went out and when a
process was heard again: an avoidance host by its commands or its announcement on
``/uam/participants``, guidance by its ``/uam/guidance_status`` or its announcement, the
recorder by the first message in its new file. Joined on the wall clock, every outage and stall
gets:

- ``back_after_s``: wall seconds from the fault until the process was heard again;
- ``first_step`` .. ``last_step``, ``steps``: the steps that were open during it (the step in
  flight when it began, through the step that went out when the process was back). Whether
  those steps waited for the process (lock-step re-sends the open step) or went on without it
  (deadline misses, which the simulator counts in ``summary.json``) is the simulator's account;
- for the recorder, ``missed_steps``: the steps whose traffic is not in the bag.

rclpy is imported only to decode messages (``uam_tools.recording.read_decoded``).
"""

import dataclasses

import numpy as np

TOPICS = ('/uam/traffic', '/uam/commands', '/uam/guidance_status', '/uam/participants')


@dataclasses.dataclass
class Heard:
    """From a recording: when each traffic step first went out and when each process spoke."""

    traffic_ns: dict[int, int]                  # step -> first log time of its traffic [ns]
    spoke_ns: dict[str, np.ndarray]             # process name -> sorted log times [ns]
    end_ns: int                                 # log time of the last recorded message [ns]

    @property
    def steps(self) -> int:
        return len(self.traffic_ns)

    def first_after(self, process: str, t_ns: int) -> int | None:
        times = self.spoke_ns.get(process, np.zeros(0, dtype=np.int64))
        later = times[times >= t_ns]
        return int(later[0]) if len(later) else None

    def open_steps(self, start_ns: int, end_ns: int) -> list[int]:
        """Steps open at some time in [start_ns, end_ns]: published by end_ns, and the next
        step published after start_ns (the last step counts as open until the end).
        """
        ordered = sorted(self.traffic_ns)
        out = []
        for index, step in enumerate(ordered[:-1]):         # the last: the final state
            following = ordered[index + 1]
            if self.traffic_ns[step] <= end_ns and self.traffic_ns[following] > start_ns:
                out.append(step)
        return out

    def unrecorded(self, final_step: int | None = None) -> list[int]:
        """Steps (counted from 0) whose traffic is not recorded: up to ``final_step`` (the
        simulator's last), or up to the last recorded one when that is not known.
        """
        last = max(self.traffic_ns, default=-1) if final_step is None else int(final_step)
        return sorted(set(range(last + 1)) - set(self.traffic_ns))


def _process_of(topic: str, msg, host_count: int) -> str | None:
    """Which launcher process a recorded message comes from ('avoid<i>', 'guidance')."""
    if topic == '/uam/guidance_status':
        return 'guidance'
    if topic == '/uam/commands':
        ids = np.frombuffer(msg.aircraft_ids, dtype=np.uint32)
        excluded = np.frombuffer(msg.excluded_ids, dtype=np.uint32)
        every = np.concatenate([ids, excluded])
        return f'avoid{int(every[0]) % host_count}' if len(every) else None
    if topic == '/uam/participants':
        if int(msg.role) == 1:
            return 'guidance'
        if int(msg.role) == 2:
            return f'avoid{int(msg.host_index)}'
    return None


def read_heard(path, host_count: int) -> Heard:
    """Scan a recording (bag directory or MCAP file; unfinished files up to their damage)."""
    from uam_tools.recording import read_decoded

    traffic_ns: dict[int, int] = {}
    spoke: dict[str, list[int]] = {}
    end_ns = 0
    for topic, log_ns, msg in read_decoded(path, topics=list(TOPICS), allow_incomplete=True):
        log_ns = int(log_ns)
        end_ns = max(end_ns, log_ns)
        spoke.setdefault('recorder', []).append(log_ns)
        if topic == '/uam/traffic':
            traffic_ns.setdefault(int(msg.step), log_ns)
            continue
        process = _process_of(topic, msg, host_count)
        if process is not None:
            spoke.setdefault(process, []).append(log_ns)
    spoke_ns = {p: np.sort(np.array(t, dtype=np.int64)) for p, t in spoke.items()}
    return Heard(traffic_ns, spoke_ns, end_ns)


def _window(heard: Heard, process: str, fault_ns: int, back_from_ns: int) -> dict:
    back_ns = heard.first_after(process, back_from_ns)
    steps = heard.open_steps(fault_ns, back_ns if back_ns is not None else heard.end_ns)
    return {'back_after_s': None if back_ns is None else round((back_ns - fault_ns) * 1e-9, 3),
            'first_step': steps[0] if steps else None, 'last_step': steps[-1] if steps else None,
            'steps': len(steps)}


def _recorder_gap(heard: Heard, died_ns: int, restarted_ns: int | None,
                  final_step: int | None = None) -> dict:
    """The steps a recorder outage left out of the bag: the first gap after it died (up to
    ``final_step`` when the run ended before the restarted recorder heard any traffic).
    """
    out = _window(heard, 'recorder', died_ns, restarted_ns or heard.end_ns + 1)
    before = [s for s, t in heard.traffic_ns.items() if t < died_ns]
    last_before = max(before) if before else -1
    gap = [s for s in heard.unrecorded(final_step) if s > last_before]
    run = gap[:1]
    for step in gap[1:]:
        if step != run[-1] + 1:
            break
        run.append(step)
    out.update(missed_steps=len(run), steps=len(run), first_step=run[0] if run else None,
               last_step=run[-1] if run else None)
    return out


def annotate(info: dict, path, host_count: int, final_step: int | None = None) -> dict:
    """Add what the recording says to every outage and stall of ``info`` (the launcher's
    record); returns ``info``.

    Args:
        final_step: the simulator's last step (its summary's ``steps``), so that steps lost
            at the end of the run count; None: up to the last recorded step.
    """
    heard = read_heard(path, host_count)
    for outage in info.get('outages', []):
        restarted = outage.get('restarted_unix_ns')
        if outage['process'] == 'recorder':
            outage.update(_recorder_gap(heard, outage['died_unix_ns'], restarted, final_step))
        else:
            outage.update(_window(heard, outage['process'], outage['died_unix_ns'],
                                  restarted or heard.end_ns + 1))
    for stall in info.get('stalls', []):
        resumed = stall.get('resumed_unix_ns') or heard.end_ns + 1
        stall.update(_window(heard, stall['process'], stall['since_unix_ns'], resumed))
    info['recorded_steps'] = heard.steps
    return info


def markdown(info: dict, sim_summary: dict | None = None) -> str:
    """The 'Process faults' section of the run report."""
    lines = ['## Process faults', '']
    outages = info.get('outages', [])
    stalls = info.get('stalls', [])
    if not outages and not stalls:
        lines.append('No process died or was stopped during the run.')
    if outages:
        lines += ['| process | pid | how it ended | at [s] | restarted after [s] | new pid | '
                  'heard again after [s] | steps open meanwhile | first | last |',
                  '|---|---|---|---|---|---|---|---|---|---|']
        for o in outages:
            how = f'killed by {o["signal"]}' if o.get('signal') else f'exit {o["returncode"]}'
            lines.append(f'| {o["process"]} | {o["pid"]} | {how} | {o["died_s"]:.1f} | '
                         f'{_or_dash(o.get("down_s"))} | {_or_dash(o.get("new_pid"))} | '
                         f'{_or_dash(o.get("back_after_s"))} | {_or_dash(o.get("steps"))} | '
                         f'{_or_dash(o.get("first_step"))} | {_or_dash(o.get("last_step"))} |')
        lines.append('')
        for o in outages:
            if o['process'] == 'recorder':
                lines.append(f'The recorder outage at {o["died_s"]:.1f} s left '
                             f'{o.get("missed_steps", "?")} steps out of the bag.')
    if stalls:
        lines += ['', '| process | pid | stopped at [s] | stopped for [s] | heard again after '
                  '[s] | steps open meanwhile | first | last |',
                  '|---|---|---|---|---|---|---|---|']
        for s in stalls:
            lines.append(f'| {s["process"]} | {s["pid"]} | {s["since_s"]:.1f} | '
                         f'{_or_dash(s.get("stopped_s"))} | {_or_dash(s.get("back_after_s"))} '
                         f'| {_or_dash(s.get("steps"))} | {_or_dash(s.get("first_step"))} | '
                         f'{_or_dash(s.get("last_step"))} |')
    if sim_summary and (outages or stalls):
        lines += ['', f'The simulator counted {sim_summary.get("deadline_misses", "?")} deadline '
                  f'misses (aircraft-steps without a command) over the run, '
                  f'{sim_summary.get("steps_at_deadline", "?")} steps integrated at the '
                  'deadline.']
    return '\n'.join(lines) + '\n'


def _or_dash(value) -> str:
    return '-' if value is None else str(value)
