"""Motion capture as a position source (Vicon, OptiTrack, Qualisys, VRPN, ... through the
`motioncapture` library, libmotioncapture's Python binding as Crazyswarm2 uses it): one rigid
body's pose -> VoEstimate (source "mocap") on vo/estimate. core.py is the numerical part,
node.py the adapter."""
