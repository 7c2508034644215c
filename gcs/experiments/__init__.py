"""Offline experiments: the closed loop without sockets, the prediction figure, the
campaign, evaluation against the simulator's truth and the reports."""
