// The type of colors.json (ilpo/assets/colors.json, served at /js/colors.json by the service),
// for `tsc` (tsconfig.json: allowArbitraryExtensions). The browser never loads this file.
declare const colors: {
  /** Colours by `method|expert kind`: the paper's figures' and REPRODUCTION.md's. */
  groups: Record<string, string>;
  /** A palette for series without a colour of their own. */
  palette: string[];
};
export default colors;
