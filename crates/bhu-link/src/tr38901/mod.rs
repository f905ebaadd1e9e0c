//! TR 38.901 §7.5 clustered channel model with the TR 36.777 Annex B aerial-UE extensions.
