"""``omni-hil robustness``: the controller over a family of plausible plants, and the margins
of one plant. family (which plants), sweep (run them in processes, judge each), margin
(bisect one parameter to where the loop fails), report (table and figures), command (the
command's two modes). docs/robustness.md says what it found."""
