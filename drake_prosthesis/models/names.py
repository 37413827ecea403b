"""The names every layer shares: the generated models' frames and joints, the
sagittal-plane rows of Drake's 3-D vectors, and the two domains of the hybrid plant.

One definition each (``generation`` writes these names into the URDFs; the plant,
the gait, the controllers and the sensors look them up), kept in a module that
imports nothing, so that a controller or a sensor needs no plant module for them.
"""

#: The socket: the prosthesis's partial thigh. The base of the subsystem of eq. 4-5,
#: the frame F_f acts in, and one end of the phase variable's stance-leg line.
SOCKET_FRAME = "prosthesis_thigh"
#: The three 1-DOF joints of the interface q_f (full-order model).
INTERFACE_JOINTS = ("socket_x", "socket_z", "socket_pitch")
#: The planar floating base (x, z, pitch) of a generated model.
BASE_JOINTS = ("base_x", "base_z", "base_pitch")
#: The prosthesis's own joints q_s (the ankle only where the model has one).
PROSTHESIS_JOINTS = ("prosthesis_knee", "prosthesis_ankle")
#: Every prosthesis joint, actuator, link and frame is named with this prefix.
PROSTHESIS_PREFIX = "prosthesis_"
#: The prosthesis foot and its contact point (the paper's point foot).
PROSTHESIS_FOOT = "prosthesis_foot"
PROSTHESIS_SOLE = "prosthesis_sole"

#: Rows of a 3-D translational vector kept in the sagittal plane (x, z).
XZ = [0, 2]
#: Row of a 3-D angular vector for pitch (about +y).
PITCH = 1

#: The hybrid plant's domains: prosthesis stance, prosthesis non-stance.
DOMAINS = ("ps", "pns")
PS, PNS = 0, 1


def is_prosthesis(name: str) -> bool:
    """True for the prosthesis's joints, actuators and outputs (u_s, q_s), False for the
    human's (u_r)."""
    return name.startswith(PROSTHESIS_PREFIX)
