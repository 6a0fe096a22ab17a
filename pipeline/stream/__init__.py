"""The product at run time: the stages joined as an async queue graph, the tracker in a process
of its own, the pose stream, live mode, and tracking a whole video offline."""
