"""pulselog.py — read the sim picker's own log (the gate's `pulse_log` option).

The picker writes what it did, on CLOCK_MONOTONIC, independent of the daemon: every pulse it
passed (`P t_ns delivered x y z`), every wave start (`W t_ns`), the onset of every injected
fault (`F device cause onset_ns`) and every safe() call (`S device t_ns reached`). Tests judge
the beam from this record, not from what the daemon says about itself, and not from wall time.
"""


class PulseLog:
    def __init__(self, path):
        self.delivered, self.passed, self.waves, self.faults, self.safes = [], [], [], [], []
        try:
            f = open(path)
        except FileNotFoundError:
            return
        with f:
            for line in f:
                w = line.split()
                if not w:
                    continue
                if w[0] == "P" and len(w) >= 6:
                    t = int(w[1])
                    self.passed.append(t)
                    if w[2] == "1":
                        self.delivered.append(t)
                elif w[0] == "W" and len(w) == 2:
                    self.waves.append(int(w[1]))
                elif w[0] == "F" and len(w) == 4:
                    self.faults.append((w[1], w[2], int(w[3])))
                elif w[0] == "S" and len(w) == 4:
                    self.safes.append((w[1], int(w[2]), w[3] == "1"))

    def onset(self):
        """The first injected fault's onset (ns), or None."""
        return min((f[2] for f in self.faults), default=None)

    def delivered_after(self, t_ns):
        return [t for t in self.delivered if t > t_ns]

    def last_delivered(self):
        return self.delivered[-1] if self.delivered else None
