"""Dynamic simulation: free-floating forward dynamics, computed torque, joint servo."""
