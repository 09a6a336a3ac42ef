"""The wire between the plant and the controller: raw units, fault injection, and both ends of each link."""
