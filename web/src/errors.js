// Errors of the .nmc decoder (docs/format.md §8.1). Every error thrown on bad input is an
// NmcError subclass whose `name` is its class name, as in Python's nmc.errors.

export class NmcError extends Error {
  constructor(message) {
    super(message);
    this.name = new.target.name;
  }
}

/** The data does not start with the magic bytes "NMC\0". */
export class NotAnNMCFileError extends NmcError {}
/** The format major version is not 1. */
export class UnsupportedVersionError extends NmcError {}
/** The data ends before everything its header announces. */
export class TruncatedFileError extends NmcError {}
/** A CRC32 does not match: the file is corrupt. */
export class ChecksumError extends NmcError {}
/** The file parses, but a field holds an impossible value. */
export class CorruptFileError extends NmcError {}
/** A valid file that this decoder cannot decode (a coding it does not implement). */
export class UnsupportedError extends NmcError {}
/** An option of decode() is out of range for this file (a level it does not have, ...). */
export class ConfigError extends NmcError {}
