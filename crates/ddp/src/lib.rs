//! Discounted infinite-horizon DDP through impacts: filled by the DDP issue; nothing here yet.
