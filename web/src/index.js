// Public API of the .nmc decoder (docs/format.md): decode, info, levelPrefixes and the errors.

export { decode, info, levelPrefixes } from './decode.js';
export {
  NmcError, NotAnNMCFileError, UnsupportedVersionError, TruncatedFileError, ChecksumError,
  CorruptFileError, UnsupportedError, ConfigError,
} from './errors.js';
